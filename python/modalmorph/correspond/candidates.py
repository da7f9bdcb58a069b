"""Modal matching without an n1 x n2 affinity matrix, for large node sets.

The same aligned features and alternation as :func:`modalmorph.correspond.matching.modal_match`, but the
affinity Z is only evaluated on candidate pairs.  Z is the squared feature distance over the mode
count, so each node's candidates are its nearest partners in feature space.

Small problems (at most :data:`SEED_NODES` nodes per shape) take every start rotation with exact
candidates: each source node's ``k`` nearest target nodes in feature space and each target node's
``k`` nearest source nodes, by blockwise BLAS distances.  A node's best partner is then always
among its candidates, so the mutual-best rule is exact and, with ``k`` >= the node counts, the
result is that of :func:`modal_match`.

Large problems are matched coarse to fine.  Profiling the former version at 10,000 / 9,000
vertices showed why: a cKDTree in the 3 x 32 = 96-dimensional feature space answers one query in
about 0.7 ms (20 s per candidate search, 7 starts x up to 12 iterations), and exact search costs
n1 n2 x 96 flops per iteration, 1e12 at 100,000 vertices.  So the start rotations are screened
on the first :data:`SCREEN_NODES` of :data:`SEED_NODES` farthest-point samples of each shape, the
winner's alternation runs on all the seeds (exact candidates, dense assignment), and the full node
sets are then matched in :data:`REFINE_ITERATIONS` alternations whose candidates are proposed
around the seed correspondences: a node's proposals are the :data:`PROPOSALS` nodes of the other
shape nearest (in space) to the partner of its nearest anchor (a matched seed node), and its
``k`` candidates the proposals nearest in feature space.  Time and memory are
O((n1 + n2) PROPOSALS p) per iteration, not O(n1 n2).

The global rule on the full sets is a greedy one-to-one matching on the candidate graph, cheapest
pair first (see :func:`sparse_assign`, which says why not LAPJVsp).
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..geometry import fit_similarity
from .matching import (MAX_ITERATIONS, ModalMatch, aligned, alternate, best_alternation, blocks, features,
                       fit_block_maps, reliable)
from ..fem.modes import Modes
from ..fem.reduced import farthest_point_sample

#: Candidates per node and direction.
CANDIDATES = 8

#: Nodes per shape of the seed alternation (all start rotations, exact candidates); problems with
#: at most this many nodes per shape are matched exactly.
SEED_NODES = 1000

#: Seeds per shape on which the start rotations are screened before the alternation on all
#: :data:`SEED_NODES` seeds: the 7 starts x up to 12 assignments of 1,000 x 1,000 took 21 of the
#: 33 s of matching at 100,000 vertices.
SCREEN_NODES = 300

#: Largest n1 x n2 for which the pipeline runs the dense matcher.  Beyond it the dense matcher's
#: repeated full assignments dominate (2,000 x 1,800 bar nodes: 110 s of matching, against 21 s
#: for the seeded candidates on 10,000 x 9,000), so the seeded matcher takes over.
DENSE_AFFINITY_LIMIT = SEED_NODES * SEED_NODES
#: Nodes of the other shape proposed per node (in space, around its anchor's partner) on the full
#: node sets; at 10,000 vertices, 64 and 128 gave the same median error (see ``docs/scale.md``).
PROPOSALS = 64
#: Alternations on the full node sets after the seed.
REFINE_ITERATIONS = 3


def _merge(n1: int, n2: int, p: int, d12, j12, d21, i21):
    """Unique candidate pairs of both directions from each side's k nearest partners (squared
    distances d, indices j / i): rows, cols, affinities and each node's nearest partner."""
    k1, k2 = j12.shape[1], i21.shape[1]
    rows = np.concatenate([np.repeat(np.arange(n1), k1), i21.ravel()])
    cols = np.concatenate([j12.ravel(), np.repeat(np.arange(n2), k2)])
    z = np.concatenate([d12.ravel(), d21.ravel()]) / p
    _, first = np.unique(rows * n2 + cols, return_index=True)
    return rows[first], cols[first], z[first], j12[:, 0], i21[:, 0]


def _proposed(A: np.ndarray, B: np.ndarray, YA: np.ndarray, YB: np.ndarray, anchor_a: np.ndarray,
              anchor_b: np.ndarray, proposals: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """For every row of A (features, positions YA): its k nearest rows of B in feature space among
    the ``proposals`` rows of B nearest in space (YB) to the partner of its nearest anchor
    (anchor_a[t] in A matched to anchor_b[t] in B).  Squared distances and indices (nA, k)."""
    proposals = int(min(proposals, B.shape[0]))
    k = int(min(k, proposals))
    owner = cKDTree(YA[anchor_a]).query(YA)[1]
    props = cKDTree(YB).query(YB[anchor_b], k=proposals)[1].reshape(anchor_b.size, proposals)
    bb = np.sum(B * B, axis=1)
    d2 = np.empty((A.shape[0], k))
    idx = np.empty((A.shape[0], k), dtype=np.int64)
    order = np.argsort(owner, kind="stable")
    starts = np.searchsorted(owner[order], np.arange(anchor_a.size + 1))
    for t in range(anchor_a.size):
        group = order[starts[t]:starts[t + 1]]
        if group.size == 0:
            continue
        cand = props[t]
        blk = A[group]
        Z = np.maximum(np.sum(blk * blk, axis=1)[:, None] + bb[cand][None, :] - 2.0 * blk @ B[cand].T, 0.0)
        part = np.argsort(Z, axis=1, kind="stable")[:, :k]
        idx[group] = cand[part]
        d2[group] = np.take_along_axis(Z, part, axis=1)
    return d2, idx


def sparse_assign(n1: int, n2: int, rows: np.ndarray, cols: np.ndarray, z: np.ndarray,
                  best1: np.ndarray, best2: np.ndarray, rule: str) -> tuple[np.ndarray, np.ndarray, str]:
    """Pairs (rows, cols) on the candidate graph and the rule applied.

    'global' is one-to-one by ascending affinity: each candidate pair, cheapest first, is kept when
    neither node is taken (a greedy matching, within a factor 2 of the minimum weight).  LAPJVsp
    (:func:`scipy.sparse.csgraph.min_weight_full_bipartite_matching`) was measured instead: on
    the 9,000 x 10,000 candidate graph it found no full matching, and on a 2,000-node seed graph
    it ran for minutes.  'mutual' is mutual best.
    """
    if rule == "global":
        order = np.argsort(z, kind="stable")
        free1 = np.ones(n1, dtype=bool)
        free2 = np.ones(n2, dtype=bool)
        take = np.zeros(order.size, dtype=bool)
        r_sorted, c_sorted = rows[order], cols[order]
        for t in range(order.size):
            i, j = r_sorted[t], c_sorted[t]
            if free1[i] and free2[j]:
                free1[i] = free2[j] = False
                take[t] = True
        r, c = r_sorted[take], c_sorted[take]
        first = np.argsort(r, kind="stable")
        return r[first], c[first], "global (greedy on the candidates)"
    mutual = np.flatnonzero(best2[best1] == np.arange(n1))
    return mutual, best1[mutual], "mutual"


def candidate_match(X1: np.ndarray, X2: np.ndarray, modes1: Modes, modes2: Modes, count: int,
                    rule: str = "global", max_affinity: float = 4.0,
                    k: int = CANDIDATES) -> ModalMatch:
    """:func:`modalmorph.correspond.matching.modal_match` on candidate pairs; same parameters, starts
    (:func:`modalmorph.correspond.matching.start_rotations`, the given orientation trusted as there) and
    result type.

    Up to :data:`SEED_NODES` nodes per shape the candidates are exact; beyond, the starts run on
    farthest-point seeds and the full sets are refined around the seed correspondences (see the
    module docstring).  ``ModalMatch.affinity`` holds each source node's affinity to its partner,
    or to its nearest candidate when unmatched.
    """
    count = int(min(count, modes1.elastic.size, modes2.elastic.size))
    F1, l1 = features(modes1, count)
    F2, l2 = features(modes2, count)
    runs = blocks(l1, l2)
    n1 = X1.shape[0]
    info = dict(match_modes=count, blocks=[r.stop - r.start for r in runs])
    if max(n1, X2.shape[0]) <= SEED_NODES:
        rows, cols, z, row_min, iteration, applied = _dense(X1, X2, F1, F2, runs, rule, max_affinity)
        info.update(matcher="dense affinity (no more nodes than the seeds)")
    else:
        s1, s2 = farthest_point_sample(X1, SEED_NODES), farthest_point_sample(X2, SEED_NODES)
        # Start screening on the first SCREEN_NODES seeds (a farthest-point sample itself), then one
        # alternation on all seeds from the winning rotation.
        t1, t2 = s1[:SCREEN_NODES], s2[:SCREEN_NODES]
        start = best_alternation(X1[t1], X2[t2], F1[t1], F2[t2], runs, rule, max_affinity)[3]
        _, rows, cols, rotation, _, maps = alternate(X1[s1], X2[s2], F1[s1], F2[s2], runs, start, rule,
                                                     max_affinity, MAX_ITERATIONS)
        rows, cols, z, row_min, iteration, applied = _refine(X1, X2, F1, F2, runs, s1[rows], s2[cols],
                                                             s1, rotation, maps, rule, max_affinity, k)
        info.update(seed_nodes=SEED_NODES,
                    matcher=(f"candidates (k={k} of {PROPOSALS} proposals around {SEED_NODES} "
                             "seed correspondences)"))
    target_index = np.full(n1, -1, dtype=np.int64)
    target_index[rows] = cols
    aff = row_min.copy()
    aff[rows] = z
    info.update(iterations=iteration, assignment=applied)
    return ModalMatch(target_index=target_index, affinity=aff, info=info)


def _step(X1, X2, F1, F2a, rule, max_affinity, candidates):
    """Assignment on candidates (rows, cols, z, best1, best2) and rejection; the kept pairs, their
    affinities, the row minima over the candidates and the rule applied."""
    n1, n2 = X1.shape[0], X2.shape[0]
    cr, cc, cz, best1, best2 = candidates
    r, c, applied = sparse_assign(n1, n2, cr, cc, cz, best1, best2, rule)
    z = _pair_affinity(F1, F2a, r, c)
    keep = reliable(z, max_affinity)
    row_min = np.full(n1, np.inf)
    np.minimum.at(row_min, cr, cz)
    return r[keep], c[keep], z[keep], row_min, applied


def _dense(X1, X2, F1, F2, runs, rule, max_affinity):
    """:func:`modalmorph.correspond.matching.best_alternation` with the dense affinity; (rows, cols, their
    affinities, row minima of Z, iterations, rule)."""
    Z, rows, cols, _, iteration, _, _ = best_alternation(X1, X2, F1, F2, runs, rule, max_affinity)
    return rows, cols, Z[rows, cols], np.min(Z, axis=1), iteration, rule


def _refine(X1, X2, F1, F2, runs, anchor1, anchor2, seeds1, rotation, maps, rule, max_affinity, k):
    """Alternations on the full node sets with candidates proposed around the anchors (matched seed
    pairs); (rows, cols, z, row minima, iterations, rule applied)."""
    dim, p = X1.shape[1], F1.shape[2]
    a = F1.reshape(F1.shape[0], -1)
    seed = np.zeros(X1.shape[0], dtype=bool)
    seed[seeds1] = True
    previous = None
    for iteration in range(1, REFINE_ITERATIONS + 1):
        F2a = aligned(F2, rotation, maps, runs)
        b = F2a.reshape(F2a.shape[0], -1)
        d12, j12 = _proposed(a, b, X1, X2, anchor1, anchor2, PROPOSALS, k)
        d21, i21 = _proposed(b, a, X2, X1, anchor2, anchor1, PROPOSALS, k)
        rows, cols, z, row_min, applied = _step(
            X1, X2, F1, F2a, rule, max_affinity,
            _merge(X1.shape[0], X2.shape[0], p, d12, j12, d21, i21))
        key = (rows.tobytes(), cols.tobytes())
        if key == previous or rows.size < dim + 1 or iteration == REFINE_ITERATIONS:
            break
        previous = key
        rotation = fit_similarity(X1[rows], X2[cols]).rotation
        maps = fit_block_maps(F1, np.einsum("ba,nbp->nap", rotation, F2), rows, cols, runs)
        anchored = seed[rows]
        if np.count_nonzero(anchored) >= dim + 1:
            anchor1, anchor2 = rows[anchored], cols[anchored]
    return rows, cols, z, row_min, iteration, applied


def _pair_affinity(F1: np.ndarray, F2: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    diff = F1[rows] - F2[cols]
    return np.sum(diff * diff, axis=(1, 2)) / F1.shape[2]
