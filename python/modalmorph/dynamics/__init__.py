"""Stage 5: Lagrange's equation by mode superposition, each mode advanced by its exact propagator."""
