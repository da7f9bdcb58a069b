"""Stage 3-4: correspondences between two shapes (modal matching, candidate matching at scale, targets of unmatched nodes)."""
