"""Modal matching without an n1 x n2 affinity matrix, for large node sets.

The same aligned features and alternation as :func:`modalmorph.matching.modal_match`, but the
affinity Z is only evaluated on candidate pairs: each source node's ``k`` nearest target nodes in
the (aligned) feature space and each target node's ``k`` nearest source nodes, found with
:class:`scipy.spatial.cKDTree`.  Since Z is the squared feature distance over the mode count, a
node's best partner is always among its candidates, so the mutual-best rule is exact; the global
rule is a minimum-weight full bipartite matching on the candidate graph (LAPJVsp,
:func:`scipy.sparse.csgraph.min_weight_full_bipartite_matching`), and falls back to mutual best
when the candidate graph has no full matching.  Time and memory are O((n1 + n2) k), not O(n1 n2).
"""
from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import min_weight_full_bipartite_matching
from scipy.spatial import cKDTree

from .geometry import fit_similarity
from .matching import (MAX_ITERATIONS, ModalMatch, aligned, blocks, features, fit_block_maps, reliable,
                       start_rotations)
from .modes import Modes

#: Candidates per node and direction.
CANDIDATES = 8

#: Largest n1 x n2 for which the pipeline builds the dense affinity matrix (8 bytes each: 400 MB).
DENSE_AFFINITY_LIMIT = 50_000_000


def candidate_pairs(F1: np.ndarray, F2: np.ndarray, k: int = CANDIDATES):
    """Candidate pairs of two feature sets (n, dim, p), both directions, and their affinities.

    Returns
    -------
    rows, cols : (c,) int arrays
        Unique (source, target) candidate pairs.
    z : (c,) array
        Their affinities Z (squared feature distance over the mode count).
    best1 : (n1,) int array
        Each source node's nearest target node in feature space.
    best2 : (n2,) int array
        Each target node's nearest source node in feature space.
    """
    p = F1.shape[2]
    a = F1.reshape(F1.shape[0], -1)
    b = F2.reshape(F2.shape[0], -1)
    k1, k2 = int(min(k, b.shape[0])), int(min(k, a.shape[0]))
    d12, j12 = cKDTree(b).query(a, k=k1)
    d21, i21 = cKDTree(a).query(b, k=k2)
    d12, j12 = d12.reshape(a.shape[0], k1), j12.reshape(a.shape[0], k1)
    d21, i21 = d21.reshape(b.shape[0], k2), i21.reshape(b.shape[0], k2)
    rows = np.concatenate([np.repeat(np.arange(a.shape[0]), k1), i21.ravel()])
    cols = np.concatenate([j12.ravel(), np.repeat(np.arange(b.shape[0]), k2)])
    z = np.concatenate([d12.ravel(), d21.ravel()]) ** 2 / p
    key = rows * b.shape[0] + cols
    _, first = np.unique(key, return_index=True)
    return rows[first], cols[first], z[first], j12[:, 0], i21[:, 0]


def sparse_assign(n1: int, n2: int, rows: np.ndarray, cols: np.ndarray, z: np.ndarray,
                  best1: np.ndarray, best2: np.ndarray, rule: str) -> tuple[np.ndarray, np.ndarray, str]:
    """Pairs (rows, cols) on the candidate graph and the rule actually applied.

    'global' is a minimum-weight full bipartite matching (every node of the smaller side matched);
    when the candidates admit none, the mutual-best pairs are returned and the rule says so.
    """
    if rule == "global":
        # Sparse matrices drop explicit zeros; an offset far below any affinity keeps them.
        weights = coo_matrix((z + 1e-12 * (1.0 + float(z.max())), (rows, cols)), shape=(n1, n2)).tocsr()
        try:
            r, c = min_weight_full_bipartite_matching(weights)
            return r, c, "global"
        except ValueError:
            rule = "mutual (no full matching on the candidates)"
    mutual = np.flatnonzero(best2[best1] == np.arange(n1))
    return mutual, best1[mutual], rule if rule != "global" else "mutual"


def candidate_match(X1: np.ndarray, X2: np.ndarray, modes1: Modes, modes2: Modes, count: int,
                    rule: str = "global", max_affinity: float = 4.0,
                    k: int = CANDIDATES) -> ModalMatch:
    """:func:`modalmorph.matching.modal_match` on candidate pairs; same parameters, starts
    (:func:`modalmorph.matching.start_rotations`) and result.

    ``ModalMatch.affinity`` holds each source node's affinity to its partner, or to its nearest
    candidate when unmatched.
    """
    count = int(min(count, modes1.elastic.size, modes2.elastic.size))
    F1, l1 = features(modes1, count)
    F2, l2 = features(modes2, count)
    runs = blocks(l1, l2)
    best = None
    for start in start_rotations(X1.shape[1]):
        run = _alternate(X1, X2, F1, F2, runs, start, rule, max_affinity, k)
        if best is None or run[0] < best[0]:
            best = run
    _, rows, cols, z, row_min, iteration, applied = best
    target_index = np.full(X1.shape[0], -1, dtype=np.int64)
    target_index[rows] = cols
    aff = row_min.copy()
    aff[rows] = z
    info = dict(match_modes=count, blocks=[r.stop - r.start for r in runs], iterations=iteration,
                assignment=applied, matcher=f"candidates (k={k}, cKDTree in feature space)")
    return ModalMatch(target_index=target_index, affinity=aff, info=info)


def _alternate(X1, X2, F1, F2, runs, rotation, rule, max_affinity, k):
    """One alternation from a start rotation, as in :mod:`modalmorph.matching`, on candidates;
    (score, rows, cols, z, row minima, iterations, rule applied)."""
    dim, n1, n2 = X1.shape[1], X1.shape[0], X2.shape[0]
    _, i0 = cKDTree(X1).query(X2 @ rotation)
    maps = fit_block_maps(F1, aligned(F2, rotation, [np.eye(r.stop - r.start) for r in runs], runs),
                          i0, np.arange(n2), runs)
    previous = None
    for iteration in range(1, MAX_ITERATIONS + 1):
        F2a = aligned(F2, rotation, maps, runs)
        cr, cc, cz, best1, best2 = candidate_pairs(F1, F2a, k)
        rows, cols, applied = sparse_assign(n1, n2, cr, cc, cz, best1, best2, rule)
        z = _pair_affinity(F1, F2a, rows, cols)
        keep = reliable(z, max_affinity)
        rows, cols, z = rows[keep], cols[keep], z[keep]
        key = (rows.tobytes(), cols.tobytes())
        if key == previous or rows.size < dim + 1:
            break
        previous = key
        rotation = fit_similarity(X1[rows], X2[cols]).rotation
        maps = fit_block_maps(F1, np.einsum("ba,nbp->nap", rotation, F2), rows, cols, runs)
    row_min = np.full(n1, np.inf)
    np.minimum.at(row_min, cr, cz)
    return float(np.mean(row_min)), rows, cols, z, row_min, iteration, applied


def _pair_affinity(F1: np.ndarray, F2: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    diff = F1[rows] - F2[cols]
    return np.sum(diff * diff, axis=(1, 2)) / F1.shape[2]
