"""Targets for every source node: matched nodes go to their partner, unmatched ones by the paper's
neighbourhood criterion after the global transform fitted to the matches."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .geometry import Similarity, fit_similarity


def node_targets(X1: np.ndarray, X2: np.ndarray, target_index: np.ndarray,
                 radius: float) -> tuple[np.ndarray, Similarity]:
    """Target position of every source node, and the similarity fitted to the matched pairs.

    An unmatched node is moved by the similarity (Horn's rotation with Umeyama's scale: the paper
    uses a rigid transform, but end-diastole and end-systole differ in size), then linked to the
    target nodes within ``radius`` of it; its target is their inverse-distance weighted mean, or the
    nearest target node when none is that close.
    """
    matched = target_index >= 0
    sim = fit_similarity(X1[matched], X2[target_index[matched]])
    targets = np.empty_like(X1)
    targets[matched] = X2[target_index[matched]]
    free = np.flatnonzero(~matched)
    if free.size:
        moved = sim.apply(X1[free])
        tree = cKDTree(X2)
        near_d, near_i = tree.query(moved)
        for row, (p, hood) in enumerate(zip(moved, tree.query_ball_point(moved, radius))):
            if hood:
                dist = np.linalg.norm(X2[hood] - p, axis=1)
                w = 1.0 / (dist + 1e-9 * radius)
                targets[free[row]] = w @ X2[hood] / w.sum()
            else:
                targets[free[row]] = X2[near_i[row]]
    return targets, sim
