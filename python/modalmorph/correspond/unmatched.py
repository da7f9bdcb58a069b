"""Targets for every source node: matched nodes go to their partner, unmatched ones by the paper's
neighbourhood criterion after the global transform fitted to the matches."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..geometry import Similarity, fit_similarity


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
        targets[free] = _neighbourhood_means(moved, X2, radius)
    return targets, sim


def _neighbourhood_means(moved: np.ndarray, X2: np.ndarray, radius: float) -> np.ndarray:
    """Inverse-distance weighted mean of the X2 nodes within ``radius`` of each moved node, or the
    nearest X2 node when none is that close (vectorised over all nodes at once)."""
    tree = cKDTree(X2)
    _, near_i = tree.query(moved)
    hoods = tree.query_ball_point(moved, radius)
    sizes = np.fromiter((len(h) for h in hoods), dtype=np.int64, count=len(hoods))
    out = X2[near_i].copy()
    if sizes.sum() == 0:
        return out
    owner = np.repeat(np.arange(len(hoods)), sizes)
    members = np.concatenate([np.asarray(h, dtype=np.int64) for h in hoods if len(h)])
    w = 1.0 / (np.linalg.norm(X2[members] - moved[owner], axis=1) + 1e-9 * radius)
    total = np.bincount(owner, weights=w, minlength=len(hoods))
    has = sizes > 0
    for a in range(X2.shape[1]):
        out[has, a] = (np.bincount(owner, weights=w * X2[members, a], minlength=len(hoods)) /
                       np.where(has, total, 1.0))[has]
    return out
