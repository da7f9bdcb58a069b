"""Refinement of the modal matching: a physically regularised coherent point drift.

The source moves by a similarity and a displacement in the span of its own low-order elastic
modes (Sclaroff and Pentland's modal alignment), y_i = s R (x_i + Phi_i w) + t, and is
registered to the target by expectation-maximisation as in coherent point drift (Myronenko and
Song, 2010), with the modes' eigenvalues as the prior precision of w (their elastic energy).  The
maths, each formula beside the function that computes it, is in ``docs/correspondence.md``.

Everything is in the normalised frames of the pipeline: each shape centred and of unit RMS
radius, so lengths here are in units of a shape's RMS radius.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import NamedTuple, Optional

import numpy as np
from scipy.linalg.lapack import dposv
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from ..fem.modes import Modes
from ..fem.reduced import farthest_point_sample, interpolate
from ..geometry import Similarity, query_workers, rotation_of

#: Weight of the uniform outlier component in the mixture (CPD's w).  0.1 lets a tenth of the
#: target be unexplained (a missing base, a part cut off by the field of view) without dragging
#: the source over it; on complete shapes it only flattens the posterior tails.
OUTLIER = 0.1
#: Source points in each target point's posterior (the k nearest registered source points).  The
#: Gaussian posterior of a farther point is below exp(-k^(2/d) / 2) of the nearest one's once
#: sigma is about a spacing, so 8 keeps the posterior within rounding of the full one late in the
#: EM, at O(n k) cost instead of O(n1 n2).
NEIGHBOURS = 8
#: Prior stiffness alpha, dimensionless: mode k's amplitude is shrunk by 1 / (1 + alpha lam_k
#: sigma^2 / s^2), lam_k its eigenvalue over the lowest elastic one.  While sigma is large (early)
#: the registration is nearly a similarity; as sigma falls to the residual, the low modes follow
#: the data and the high ones stay damped.
STIFFNESS = 30.0
#: Concentration of the normals' Watson factor exp(kappa (|n_y . n_z| - 1)) in the posterior
#: (dimensionless; unsigned normals, so inconsistently oriented cells need no repair).  2 halves
#: the weight of a pair whose surfaces meet at 45 degrees and divides it by 7 at 90 degrees: it
#: stops a contour from sliding round a bend (Sunnybrook HF slice 7: 0.73 -> 0.89) without
#: outvoting the positions, since the normals are turned by the similarity only, not by the modal
#: displacement (5 lost the CAP endocardium ED -> ES: 0.53 -> 0.22; see docs/correspondence.md).
NORMAL_CONCENTRATION = 2.0
#: Concentration rho of the rotation prior of the similarity-first path, log p(R) = rho N_P
#: tr(R^T R_start).  Against the data's (s / sigma^2) tr(R^T C) it weighs rho sigma^2 / s^2 of a
#: well-posed shape's rotational information: it holds the start while sigma is large and fades
#: as the fit sharpens, so it only decides a spin the data leave open.  Without it the
#: similarity-only EM turned real ED -> ES slices (Sunnybrook HF slices 1 and 4, one scanner
#: frame) by 40 and 29 degrees, and the released modes kept the turn; 10 keeps them at 6 and 12
#: (as the free-mode path) and the turned bench contours at 0.93-0.97; 1 is too weak (26 and 20).
SPIN_PRIOR = 10.0
#: Concentration rho of the rotation prior (as :data:`SPIN_PRIOR`, about its own start) of the
#: run that continues a contour's kept registration against the whole contour
#: (:func:`register_vertices`).  That run starts at the kept path's small sigma^2, where rho
#: sigma^2 / s^2 is about 0.5-1 of the data's rotational information: it re-settles the modes and
#: the slide along the contour, and turns only as far as the data clearly ask.  Measured
#: (precision of the synthetic contour / Sunnybrook HF slice 7; turn of the real one-frame
#: Sunnybrook HF slices 1, 2 and 4 with bars, 16, 22 and 7 degrees before): 0 gives 0.83 / 0.95
#: but turns those slices 25, 33 and 19 degrees; 1,000 gives 0.82 / 0.94 and 16, 22 and 7.
ONWARD_SPIN = 1000.0
#: A contour's third path leaves the start by the similarity alone without a rotation prior, then
#: releases the modes, and continues against the whole contour as the other two do
#: (:func:`register_vertices`); it replaces the better of those only when its fit there is nearly
#: undeformed (:data:`CONGRUENT_ENERGY`) and its sigma^2 lower by more than this fraction.  Why the
#: path: the modal start of a contour turned 12-27 degrees can be 10-25 degrees short, and
#: :data:`SPIN_PRIOR` holds it there (``bench/bench_sweep.py`` draws: precision 0.00-0.46 where
#: rigid CPD reaches 0.64-1.00).  Why not sigma^2 alone: on the real one-frame Sunnybrook ED -> ES
#: slices the path's unprompted turn fits better still (HF slices 1, 2 and 4: sigma^2 13-38 % lower
#: for turns of 30-51 degrees; the drawn wins up to 23 %), so at every margin tried (0, 2, 5, 10,
#: 20 %) one turned 45 degrees further (13-28 of the 64 runs of both elements and directions by
#: more than a degree), while 20 % gave up every gain of seeds 2026 and 7.  With the energy test,
#: 0.5 % keeps near-ties out (chosen before the hold-out seeds 21-30, where 0 would have added 0.52:
#: two gains at ratios 0.995-0.997, one loss of 0.006); 2 % gave up 0.65 (seed 2026) and 1.95
#: (seeds 21-30) of the gains below.
FREE_SPIN_MARGIN = 0.005
#: Largest elastic energy w^T Lambda w (the prior's quadratic form; Lambda the modes' eigenvalues
#: over the lowest elastic one; normalised units^2) of the third contour path's final fit at which
#: it may be kept (:data:`FREE_SPIN_MARGIN`).  The rotation prior guards against a real
#: deformation, under which sigma^2 prefers the turn that lines the shapes' features up; a pair
#: congruent up to a similarity and a slight warp has its rotation set by its outline, and there
#: sigma^2 may decide.  Measured on that fit: the drawn contours it lifts from below 0.5 to 1.00
#: (sweep seeds 2026, 7, 11-13) have 0.0001-0.0006, every drawn gain there at most 0.0015; the real
#: one-frame Sunnybrook slices (HF and N, ED -> ES and ES -> ED, Sclaroff's element and bars)
#: 0.0021 or more, the energy of the lowest mode alone at 4.6 % of the RMS radius.  The value
#: was first 0.0015, the top of the drawn gains; sum of precision of the drawn contours (the 13
#: bench cases' five included in the first two), before -> after: seed 2026 17.03 -> 19.68, seed 7
#: 16.49 -> 17.85, seeds 11-13 39.93 -> 41.66, and 192 contours of seeds 21-30, drawn after it was
#: chosen, 164.67 -> 173.73; none lower, and no real slice's turn changed.  Seeds 41, 5, 101, 202
#: and 303, drawn later, had a right third path just above it (seed 303 case 22, an N slice 3
#: turned 15 degrees: energy 0.0015, sigma^2 19 % lower, precision 1.00 against 0.19), so it is
#: now 0.0018, halfway between the drawn gains and the real slices.  There (Sclaroff's element /
#: bars, 373 drawn contours each): seeds 41, 5, 101, 202, 303 83.44 -> 84.25 / 83.16 -> 83.16,
#: seeds 21-30 174.74 -> 174.74 / 175.61 -> 176.78, seeds 2026, 7 and 11-13 unchanged; none lower,
#: and none of the 64 real runs' turns changed.  Cost: its three EM runs, 35-40 % more CPU per
#: contour match.  All of these, and the margins above: ``python bench/bench_contour_paths.py``.
CONGRUENT_ENERGY = 0.0018
#: Elastic modes in the displacement basis.
DEFORMATION_MODES = 32
#: Most EM iterations, and the relative change of sigma^2 below which the EM stops.
MAX_ITERATIONS = 150
TOLERANCE = 1e-4
#: Relative change of sigma^2 per iteration below which the EM is extrapolated after every two
#: plain iterations (:func:`_extrapolated`, SQUAREM).  Only the slow tail is extrapolated: while
#: sigma^2 still falls fast the EM is annealing, choosing its basin, and must not be hurried.
#: On the drawn sweep's cases (bench/bench_sweep.py, seeds 2026 and 7) 1e-2 cut the EM
#: iterations by 34 % on the contours and 25 % on the surfaces at the same precision (sums 17.06
#: -> 17.03 and 16.44 -> 16.49 on the contours, 28.28 -> 28.29 and 26.57 -> 26.64 on the
#: surfaces); 3e-2 cut a few more and lost 0.06-0.57 on the contours.  0 turns it off.
ACCELERATION_ONSET = 1e-2
#: Largest extrapolation factor |a|: a jump covers at most 2 |a| = 8 plain iterations of a straight
#: tail.  Fixed: Varadhan and Roland's scheme grows it (x 4) after each kept jump it capped, and
#: with jumps also kept on sigma^2 (see :func:`register`) it grew to 256 along a slide and blew
#: rounding up into the path choices: Sunnybrook HF slice 1 matched in its own pose and turned 40
#: degrees differed by 25 % of the diagonal; with the bound fixed, by 2e-7.
EXTRAPOLATION_LIMIT = 4.0
#: Farthest-point samples per shape of the coarse EM (exact posterior, O(m^2) per iteration), and
#: of the fine EM on larger shapes (k-nearest posterior).  The r + 7 parameters of the motion are
#: determined many times over by a thousand points; the fine stage settles them at the spacing
#: of a few thousand, and every vertex then moves by the fitted field.
COARSE_POINTS = 1000
FIT_POINTS = 4000
#: Smallest sigma^2 (normalised units^2): an exact self-match drives sigma^2 to zero.
SIGMA2_FLOOR = 1e-12


@dataclass(frozen=True)
class Registration:
    """The registration of every source point onto the target, in the target's normalised frame.

    Attributes
    ----------
    positions : (n1, dim) array
        Registered source points y_i = s R (x_i + Phi_i w) + t.
    similarity : Similarity
        s, R, t (normalised source frame to normalised target frame).
    weights : (r,) array
        Modal amplitudes w, in normalised length units (the modes have unit RMS displacement).
    sigma2 : float
        Final variance of the mixture, normalised units^2.
    outlier_constant : float
        CPD's c = (2 pi sigma^2)^(d/2) w_o / (1 - w_o) n1 / n2 at the final sigma^2.
    iterations : int
        EM iterations run.
    converged : bool
        Whether the EM stopped because sigma^2 settled (a relative change below its tolerance),
        not at its iteration limit or on a posterior that lost its mass.
    """

    positions: np.ndarray
    similarity: Similarity
    weights: np.ndarray
    sigma2: float
    outlier_constant: float
    iterations: int
    converged: bool = True

    def confidence(self, matched: np.ndarray) -> np.ndarray:
        """Posterior that a target point at ``matched`` (n1, dim), the point matched to each source
        point, was drawn by that source point's Gaussian rather than by the outlier component:
        g / (g + c), g = exp(-|matched - y|^2 / (2 sigma^2)); in [0, 1]."""
        d2 = np.sum((matched - self.positions) ** 2, axis=1)
        g = np.exp(-0.5 * d2 / self.sigma2)
        return g / (g + self.outlier_constant)


def squared_lengths(points: np.ndarray) -> np.ndarray:
    """|p|^2 of each row of ``points`` (m, dim), in squared units (np.sum(points**2, axis=1))."""
    return np.add.reduce(points * points, axis=1)


def outlier_constant(sigma2: float, dim: int, n1: int, n2: int, outlier: float) -> float:
    """CPD's uniform-component constant c = (2 pi sigma^2)^(d/2) w_o / (1 - w_o) n1 / n2."""
    return float((2.0 * np.pi * sigma2) ** (0.5 * dim) * outlier / (1.0 - outlier) * n1 / n2)


#: Exponent (relative to its row's largest, which contributes 1) below which a Gaussian is left out
#: of the posterior: exp(-50) = 2e-22, so even a thousand such terms change a row's sum by less
#: than half its last bit, and each dropped P_ij is below 1e-21.  numpy's exp is slow on tiny
#: results, most of the terms late in the EM (on the CAP endocardium 120 -> 107 the cut-off takes
#: 0.55-0.6 of the time of np.exp of every term; bench/bench_matching.py).
EXP_CUTOFF = -50.0


#: Entries of the exact posterior's exponents formed at once (a block of target rows): 2 MB
#: arrays stay in the cache through the block's passes (distance, Watson factor, shift,
#: exponential, row sums) instead of each pass streaming the whole n2 x n1 array through memory,
#: and a paper-size posterior (up to 262,144 entries) is one block, without the per-block calls.
#: mm.match (Sclaroff), least of 5 interleaved in-process runs, blocks of 16,384 / 131,072 /
#: 262,144 / 524,288 entries: contour 200 -> 170 159 / 151 / 152 / 155 ms, surface 200 -> 170
#: 159 / 149 / 151 / 151, CAP ED -> ES 600 -> 520 1589 / 1551 / 1518 / 1517, surface 400 -> 360
#: 588 / 572 / 549 / 558, surface 1000 -> 900 3313 / 3176 / 3052 / 3163 (load about 3.5).
POSTERIOR_BLOCK = 262144


def _exp(x: np.ndarray, out: Optional[np.ndarray] = None) -> np.ndarray:
    """np.exp(x) where x >= :data:`EXP_CUTOFF`, 0 elsewhere (the same shape), into ``out`` (an
    array of x's shape, overwritten; a new one when None).  The ufunc's mask (``where``) skips the
    rest in place, without gathering and scattering the live entries (CAP endocardium 120 -> 107
    late in the EM: 0.030 ms a call against 0.046 ms; bench/bench_matching.py)."""
    if out is None:
        out = np.zeros(x.shape)
    else:
        out.fill(0.0)
    np.exp(x, out=out, where=x >= EXP_CUTOFF)
    return out


def _dense_gaussians(Y: np.ndarray, Z: np.ndarray, scale: float,
                     normals: Optional[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, ...]:
    """The exact posterior's Gaussians g (n2, n1), each row shifted by its largest exponent, the
    shifts top (n2,) and the row sums (n2,) (see :func:`e_step`), formed by blocks of target rows
    (:data:`POSTERIOR_BLOCK` entries; a posterior of one block is formed as it is returned, without
    copies).

    ``scale`` is -1 / (2 sigma^2); ``normals`` = (kappa NY (n1, dim), NZ (n2, dim)), the source
    normals already scaled by the Watson concentration, or None.  Every entry gets the arithmetic
    of the whole-array passes (the same distance, product and exponential of the same operands),
    so the result does not depend on the block size.  A block has two rows or more (unless Z has
    one): numpy takes the Watson product of a single row as a matrix-vector product, whose
    rounding differs from the matrix product's.
    """
    n1, n2 = Y.shape[0], Z.shape[0]
    turned, nz = (None, None) if normals is None else (normals[0].T, normals[1])
    rows = max(2, POSTERIOR_BLOCK // max(n1, 1))
    if rows >= n2:
        return _gaussian_rows(Y, Z, scale, nz, turned, np.empty((n2, n1)))
    g, top, total = np.empty((n2, n1)), np.empty(n2), np.empty(n2)
    bounds = list(range(0, n2, rows)) + [n2]
    if bounds[-1] - bounds[-2] == 1:
        del bounds[-2]                                   # the last row joins the block before it
    for start, stop in zip(bounds[:-1], bounds[1:]):
        block = slice(start, stop)
        _, top[block], total[block] = _gaussian_rows(Y, Z[block], scale,
                                                     None if nz is None else nz[block], turned,
                                                     g[block])
    return g, top, total


def _gaussian_rows(Y: np.ndarray, Z: np.ndarray, scale: float, nz: Optional[np.ndarray],
                   turned: Optional[np.ndarray], out: np.ndarray) -> tuple[np.ndarray, ...]:
    """:func:`_dense_gaussians` of the target rows Z (m, dim), their normals nz (m, dim) and the
    scaled source normals' transpose ``turned`` (dim, n1) (None: no Watson factor): the Gaussians
    (m, n1), written into ``out`` (an (m, n1) array, overwritten), their shifts and row sums."""
    e = cdist(Z, Y, "sqeuclidean")
    e *= scale
    if turned is not None:
        cos = nz @ turned
        np.abs(cos, out=cos)
        e += cos
    return _shifted_exp(e, out)


def _shifted_exp(e: np.ndarray, out: Optional[np.ndarray] = None) -> tuple[np.ndarray, ...]:
    """Each row of the exponents e (m, k) shifted by its largest entry (e is overwritten) and
    exponentiated (:func:`_exp`, into ``out`` when given): the Gaussians, the shifts (m,) and the
    Gaussians' row sums (m,)."""
    shift = np.maximum.reduce(e, axis=1)
    e -= shift[:, None]
    g = _exp(e, out)
    return g, shift, np.add.reduce(g, axis=1)


def e_step(Y: np.ndarray, Z: np.ndarray, sigma2: float, outlier: float, k: Optional[int],
           normals: Optional[tuple[np.ndarray, np.ndarray]] = None, kappa: float = 0.0,
           zz: Optional[np.ndarray] = None):
    """Posterior masses of the mixture: exact when ``k`` is None, else truncated to each target
    point's k nearest source points (a k-d tree query, O(n2 k log n1)).

    With ``normals`` = (NY (n1, dim), NZ (n2, dim)), unit and unsigned, each Gaussian is weighted
    by the Watson factor exp(kappa (|ny_i . nz_j| - 1)): a source point whose surface is turned
    against the target's there explains it less (the M-step is unchanged).  ``zz``: the target
    points' squared lengths |z_j|^2 (n2,), when the caller keeps them over iterations (None:
    computed here).

    Returns P1 (n1,) = sum_j P_ij, PZ (n1, dim) = sum_j P_ij z_j, sum_ij P_ij |z_j|^2 and
    N_P = sum_ij P_ij.
    """
    n1, dim = Y.shape
    dense = k is None or k >= n1
    watson = normals is not None and kappa > 0
    # e_ij = -|z_j - y_i|^2 / (2 sigma^2) + kappa |ny_i . nz_j|: the log of each Gaussian times its
    # Watson factor, but for the factor's constant exp(-kappa), which goes onto the outlier term.
    # Each row is shifted by its largest exponent for the sums, then the shift is undone in the
    # outlier term, so a tiny sigma^2 cannot underflow every Gaussian of a row to zero.
    if dense:
        # kappa |nz . ny| = |nz . (kappa ny)|: on the exact posterior the factor goes on the n1 source
        # normals, not on the n2 x n1 products (exact for kappa a power of 2; the operands keep their
        # layouts, so numpy picks the same product).
        g, top, total = _dense_gaussians(Y, Z, -0.5 / sigma2,
                                         (kappa * normals[0], normals[1]) if watson else None)
    else:
        d, idx = cKDTree(Y).query(Z, k=int(k), workers=query_workers(len(Z)))
        idx = idx.reshape(Z.shape[0], -1)
        e = (d * d).reshape(idx.shape) * (-0.5 / sigma2)
        if watson:
            cos = kappa * np.einsum("jkd,jd->jk", normals[0][idx], normals[1])
            np.abs(cos, out=cos)
            e += cos
        g, top, total = _shifted_exp(e)
    c = outlier_constant(sigma2, dim, n1, Z.shape[0], outlier)
    # c exp(kappa - top), capped where the outlier alone explains the row (exp would overflow).
    uniform = np.exp(np.minimum(np.log(c) + (kappa if watson else 0.0) - top, 700.0))
    # P_ij = g_ij r_j with r_j = 1 / (sum_i g_ij + uniform_j); the sums over j take r as weights.
    r = 1.0 / (total + uniform)
    rows = total * r
    pzz = float(rows @ (squared_lengths(Z) if zz is None else zz))
    if dense:
        weights = np.empty((Z.shape[0], dim + 1))
        weights[:, 0] = r
        np.multiply(Z, r[:, None], out=weights[:, 1:])
        sums = g.T @ weights
        return sums[:, 0], np.ascontiguousarray(sums[:, 1:]), pzz, float(np.add.reduce(rows))
    flat, p = idx.ravel(), (g * r[:, None]).ravel()
    P1 = np.bincount(flat, weights=p, minlength=n1)
    kk = idx.shape[1]
    PZ = np.column_stack([np.bincount(flat, weights=p * np.repeat(Z[:, a], kk), minlength=n1)
                          for a in range(dim)])
    return P1, PZ, pzz, float(np.add.reduce(rows))


def m_step_similarity(U: np.ndarray, P1: np.ndarray, PZ: np.ndarray,
                      prior: Optional[tuple[np.ndarray, float]] = None) -> Similarity:
    """s, R, t minimising sum_i P1_i |zhat_i - (s R u_i + t)|^2, zhat_i = PZ_i / P1_i (weighted
    Horn / Umeyama): the similarity part of the M-step for the deformed source U = X + Phi w.

    Written from the posterior sums, so no small P1_i divides: with N = sum P1, the centroids
    mu_u = sum P1 u / N and mu_z = sum PZ / N, and the cross-covariance
    C = sum_i (PZ_i - P1_i mu_z)(u_i - mu_u)^T, R maximises tr(R^T (C + k R0))
    (:func:`modalmorph.geometry.rotation_of`), s = tr(R^T C) / sum_i P1_i |u_i - mu_u|^2 and
    t = mu_z - s R mu_u.  ``prior`` = (R0, k): the rotation's von Mises-Fisher prior (see
    :func:`modalmorph.geometry.fit_similarity`; k in the units of sum P1 |u|^2)."""
    total = float(np.add.reduce(P1))
    mu_u, mu_z = P1 @ U / total, np.add.reduce(PZ, axis=0) / total
    a = U - mu_u
    C = (PZ - P1[:, None] * mu_z).T @ a
    R = rotation_of(C if prior is None or prior[1] <= 0 else C + prior[1] * np.asarray(prior[0]))
    denom = float(P1 @ squared_lengths(a))
    scale = float(np.add.reduce(R * C, axis=None)) / denom if denom > 0 else 1.0
    if not math.isfinite(scale) or scale <= 0:
        scale = 1.0
    return Similarity(rotation=R, scale=scale, translation=mu_z - scale * mu_u @ R.T)


def m_step_modes(X: np.ndarray, Phi: np.ndarray, lam: np.ndarray, sim: Similarity, P1: np.ndarray,
                 PZ: np.ndarray, sigma2: float, n_p: float, stiffness: float) -> np.ndarray:
    """Modal amplitudes w given the similarity: the r x r system
    (s^2 Phi^T D Phi + alpha sigma^2 N_P Lambda) w = s^2 Phi^T D q,
    D = diag(P1) per component, q_i = R^T (zhat_i - t) / s - x_i (the virtual target carried back
    into the source frame).  Symmetric positive definite (Lambda > 0), solved by Cholesky (LAPACK's
    posv, what scipy.linalg.solve(assume_a='pos') calls, without its per-call checks)."""
    n1, dim, r = Phi.shape
    s, R, t = sim.scale, sim.rotation, sim.translation
    # P1_i q_i = R^T (PZ_i - P1_i t) / s - P1_i x_i, without dividing by small P1_i.
    p1 = P1[:, None]
    Pq = (PZ - p1 * t) @ R / s - p1 * X
    F = Phi.reshape(n1 * dim, r)
    A = F.T @ (Phi * p1[:, :, None]).reshape(n1 * dim, r)
    b = F.T @ Pq.ravel()
    lhs = s * s * A
    lhs.reshape(-1)[::r + 1] += stiffness * sigma2 * n_p * lam          # its diagonal, in place
    _, w, info = dposv(lhs, s * s * b, overwrite_a=1, overwrite_b=1)
    if info != 0:
        raise np.linalg.LinAlgError(f"the modal system is not positive definite (posv info {info})")
    return w


def displaced(X: np.ndarray, Phi: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The deformed source x_i + Phi_i w (n, dim) for the basis Phi (n, dim, r) and amplitudes w
    (r,), as one (n dim, r) matrix-vector product: numpy's stacked Phi @ w, a (dim, r) product
    per point, takes 8-11 us on the CAP endocardium's 120 x 3 x 32 and this 2.4-2.9 (timeit of both
    on that basis with random amplitudes, least of 5 repeats); equal to rounding (2.7e-16 relative
    there)."""
    n, dim, r = Phi.shape
    return X + (Phi.reshape(n * dim, r) @ w).reshape(n, dim)


def register(X: np.ndarray, Z: np.ndarray, Phi: np.ndarray, lam: np.ndarray, start: Similarity,
             sigma2: float, weights: Optional[np.ndarray] = None, outlier: float = OUTLIER,
             neighbours: Optional[int] = NEIGHBOURS,
             stiffness: float = STIFFNESS, iterations: int = MAX_ITERATIONS,
             tolerance: float = TOLERANCE,
             normals: Optional[tuple[np.ndarray, np.ndarray]] = None,
             kappa: float = NORMAL_CONCENTRATION, spin: float = 0.0,
             accelerate: float = ACCELERATION_ONSET) -> Registration:
    """EM registration of source points X onto target points Z.

    Parameters
    ----------
    X : (n1, dim) array
        Source points, normalised source frame.
    Z : (n2, dim) array
        Target points, normalised target frame.
    Phi : (n1, dim, r) array
        Displacement basis at the source points (elastic modes, unit RMS displacement each);
        r = 0 registers by the similarity alone.
    lam : (r,) array
        The modes' eigenvalues over the lowest elastic one (dimensionless, > 0).
    start : Similarity
        Initial s, R, t.
    sigma2 : float
        Initial variance, normalised units^2.
    weights : (r,) array or None
        Initial modal amplitudes w (None: 0).
    outlier, neighbours, stiffness : float, int or None, float
        See :data:`OUTLIER`, :data:`NEIGHBOURS` (None: exact posterior), :data:`STIFFNESS`.
    iterations, tolerance : int, float
        Most EM iterations; stop once sigma^2 changes by less than ``tolerance`` of itself.
    normals : tuple of (n1, dim) and (n2, dim) arrays, or None
        Unsigned unit normals at X and Z (:mod:`modalmorph.correspond.normals`); the source's
        turn with the fitted rotation.  None: positions only.
    kappa : float
        See :data:`NORMAL_CONCENTRATION`.
    spin : float
        Concentration rho >= 0 of a von Mises-Fisher prior on the rotation about the start's,
        log p(R) = rho N_P tr(R^T R_start) (dimensionless per unit posterior mass; 0: none; see
        :data:`SPIN_PRIOR`).
    accelerate : float
        Relative change of sigma^2 per iteration below which the iterations are extrapolated
        (see :data:`ACCELERATION_ONSET`; 0: plain EM).  An extrapolation costs one iteration, which
        is counted.

    Returns
    -------
    Registration
    """
    n1, dim = X.shape
    w = np.zeros(Phi.shape[2]) if weights is None else np.asarray(weights, dtype=np.float64)
    sigma2 = max(float(sigma2), SIGMA2_FLOOR)
    U = displaced(X, Phi, w)
    state = _State(start, w, U, start.apply(U), sigma2)
    zz = squared_lengths(Z)

    def step(current: _State) -> Optional[_State]:
        """One EM iteration from ``current`` (None: the posterior lost all its mass)."""
        sim, w, U, Y, sigma2 = current
        turned = None if normals is None else (normals[0] @ sim.rotation.T, normals[1])
        P1, PZ, pzz, n_p = e_step(Y, Z, sigma2, outlier, neighbours, turned, kappa, zz)
        if n_p <= 1e-12:
            return None
        # The prior log p(R) = spin N_P tr(R^T R0) against the data term's (s / sigma^2) tr(R^T C):
        # in C's units its concentration is spin N_P sigma^2 / s.
        prior = None if spin <= 0 else (start.rotation, spin * n_p * sigma2 / sim.scale)
        sim = m_step_similarity(U, P1, PZ, prior)
        if w.size:
            w = m_step_modes(X, Phi, lam, sim, P1, PZ, sigma2, n_p, stiffness)
            U = displaced(X, Phi, w)
        Y = sim.apply(U)
        # sigma^2 = sum_ij P_ij |z_j - y_i|^2 / (N_P d), expanded over the new Y.
        residual = pzz - 2.0 * float(np.add.reduce(PZ * Y, axis=None)) + float(P1 @ squared_lengths(Y))
        return _State(sim, w, U, Y, max(residual / (n_p * dim), SIGMA2_FLOOR))

    iteration = 0
    converged = False
    history = [state]                     # consecutive plain iterations since the last extrapolation
    while iteration < iterations:
        new = step(state)
        if new is None:
            break
        iteration += 1
        previous, state = state, new
        change = abs(state.sigma2 - previous.sigma2)
        if change <= tolerance * previous.sigma2:
            converged = True
            break
        history = history[-2:] + [state]
        if len(history) < 3 or change > accelerate * previous.sigma2 or iteration == iterations:
            continue
        jumped = _extrapolated(history, X, Phi, EXTRAPOLATION_LIMIT)
        history = [state]
        if jumped is None:
            continue
        landed = step(jumped)
        iteration += 1
        if landed is None:
            continue
        # The jump is kept when it lands nearer a fixed point than the plain iterations had come
        # (its own step is shorter than their last one), or further down the descent (sigma^2
        # lower than they reached by more than the tolerance, a change that counts, so rounding
        # cannot tip it).  The step alone rejects a jump along a slow slide, where the EM's steps
        # lengthen as it goes on down: on the Sunnybrook 32 -> 28 contour the similarity path
        # kept 7 of 28 jumps and took 102 iterations, 52 with both tests.
        lower = landed.sigma2 < (1.0 - tolerance) * state.sigma2
        if lower or _step_length(jumped, landed) < _step_length(previous, state):
            converged = abs(landed.sigma2 - jumped.sigma2) <= tolerance * jumped.sigma2
            state = landed
            history = [state]
            if converged:
                break
    sim, w, _, Y, sigma2 = state
    c = outlier_constant(sigma2, dim, n1, Z.shape[0], outlier)
    return Registration(positions=Y, similarity=sim, weights=w, sigma2=sigma2,
                        outlier_constant=c, iterations=iteration, converged=converged)


class _State(NamedTuple):
    """One EM iterate of :func:`register`: s R t, w, the deformed source X + Phi w, the registered
    points y and sigma^2."""

    similarity: Similarity
    weights: np.ndarray
    deformed: np.ndarray
    positions: np.ndarray
    sigma2: float


def _parameters(state: _State) -> np.ndarray:
    """theta of an EM iterate: s R (row by row), t, w and log sigma^2, one vector."""
    sim = state.similarity
    return np.concatenate([(sim.scale * sim.rotation).ravel(), sim.translation, state.weights,
                           [math.log(state.sigma2)]])


def _step_length(before: _State, after: _State) -> float:
    """|theta_after - theta_before| (:func:`_parameters`): how far one EM iteration moved."""
    return float(np.linalg.norm(_parameters(after) - _parameters(before)))


def _extrapolated(history: list, X: np.ndarray, Phi: np.ndarray,
                  limit: float) -> Optional[_State]:
    """The squared extrapolation (SQUAREM; Varadhan and Roland, 2008) of three consecutive EM
    iterates theta_0, theta_1, theta_2 (``history``, :class:`_State`): with r = theta_1 - theta_0
    and v = theta_2 - 2 theta_1 + theta_0, theta' = theta_0 - 2 a r + a^2 v, a = -|r| / |v|
    (at most -1; a = -1 is theta_2).  theta holds s R (a dim x dim matrix), t, w and log sigma^2;
    s R is taken back to a scaled rotation by its polar factor.  |a| is capped at ``limit``.
    Returns the extrapolated iterate; None when the steps do not bend (v = 0) or the
    extrapolation is not a finite, positively scaled similarity."""
    t0, t1, t2 = (_parameters(h) for h in history)
    r, v = t1 - t0, t2 - 2.0 * t1 + t0
    nv = float(np.linalg.norm(v))
    if not nv > 0.0:
        return None
    a = min(-float(np.linalg.norm(r)) / nv, -1.0)
    a = max(a, -limit)
    theta = t0 - 2.0 * a * r + a * a * v
    if not np.all(np.isfinite(theta)):
        return None
    dim = X.shape[1]
    A = theta[:dim * dim].reshape(dim, dim)
    R = rotation_of(A)
    scale = float(np.add.reduce(R * A, axis=None)) / dim
    if not scale > 0.0:
        return None
    w = theta[dim * dim + dim:-1]
    sim = Similarity(rotation=R, scale=scale, translation=theta[dim * dim:dim * dim + dim])
    U = displaced(X, Phi, w)
    sigma2 = max(math.exp(min(float(theta[-1]), 700.0)), SIGMA2_FLOOR)
    return _State(sim, w, U, sim.apply(U), sigma2)


def vertex_basis(modes: Modes, count: int, vertices: np.ndarray, nodes: Optional[np.ndarray] = None,
                 sigma: Optional[float] = None) -> tuple[np.ndarray, np.ndarray]:
    """The displacement basis Phi (n, dim, r) at every vertex and its eigenvalues over the lowest
    elastic one (r,): the ``count`` lowest elastic modes, each scaled to unit RMS displacement over
    the model's nodes.

    On the reduced Sclaroff path (``nodes`` the model's nodes and ``sigma`` its Gaussian width,
    normalised units) every vertex's displacement is the element's interpolation
    u(X) = R(X) a + sum_k c_k g_k(X) (:func:`modalmorph.fem.reduced.interpolate`); otherwise every vertex is
    a model node and the modes are read as they are.
    """
    idx = modes.elastic[:max(1, int(count))]
    rms = np.sqrt(np.mean(np.sum(modes.vectors[:, :, idx] ** 2, axis=1), axis=0))
    rms = np.where(rms > 0, rms, 1.0)
    if nodes is None:
        Phi = modes.vectors[:, :, idx] / rms
    else:
        rigid = None if modes.rigid_coefficients is None else modes.rigid_coefficients[:, idx] / rms
        Phi = interpolate(vertices, nodes, sigma, modes.coefficients[:, idx] / rms, rigid)
        Phi = Phi.reshape(vertices.shape[0], vertices.shape[1], idx.size)
    lam = modes.values[idx] / max(float(modes.values[idx[0]]), np.finfo(float).tiny)
    return Phi, np.maximum(lam, 1.0)


def spread_variance(Y: np.ndarray, Z: np.ndarray) -> float:
    """CPD's start sigma^2: the mean squared distance over every pair (y_i, z_j), per coordinate,
    in O(n1 + n2): E|z - y|^2 = E|z|^2 + E|y|^2 - 2 E[z] . E[y]."""
    my, mz = Y.mean(axis=0), Z.mean(axis=0)
    total = np.mean(np.sum(Y * Y, axis=1)) + np.mean(np.sum(Z * Z, axis=1)) - 2.0 * float(my @ mz)
    return float(total) / Y.shape[1]


def register_vertices(V1: np.ndarray, V2: np.ndarray, Phi: np.ndarray, lam: np.ndarray,
                      start: Similarity, normals: Optional[tuple[np.ndarray, np.ndarray]] = None,
                      between: Optional[tuple[np.ndarray, np.ndarray]] = None,
                      samples: Optional[dict] = None, **options) -> Registration:
    """:func:`register` of every source vertex V1 (n1, dim) onto the target vertices V2 (n2, dim).

    Started from ``start`` (the similarity fitted to the modal matches, or the given orientation
    when they are uninformative: :data:`modalmorph.correspond.vertices.INFORMATIVE_OBJECTIVE`)
    with w = 0 and CPD's global sigma^2 (:func:`spread_variance`), so the start sets the basin
    and the data the rest.  Two paths leave the start: the modes free from the first step, and
    the similarity settled first with the modes released from its end; the one with the smaller
    final sigma^2 is kept (contours: two more, see below).  Coarse to fine: the EM runs with the
    exact posterior on at most :data:`COARSE_POINTS` farthest-point samples of each shape; larger
    shapes then continue on at most :data:`FIT_POINTS` samples with the posterior truncated to
    :data:`NEIGHBOURS` neighbours.  Finally every source vertex moves by the fitted field: the
    returned positions are y_i = s R (x_i + Phi_i w) + t for all of V1.  ``normals``: unsigned
    unit normals of V1 and V2 (each (n, dim)) or None.  ``between``: points of a contour target
    between its vertices and their unsigned normals (:func:`modalmorph.correspond.normals.segment_points`,
    normalised target frame) or None.  When the whole target is the coarse one, both paths
    then continue against the vertices and those points together, so that the source settles
    on the contour, not on its vertex sample, and the one with the smaller sigma^2 there is kept;
    a fourth path, the second one run against the whole contour from the start, replaces it when
    it fits better with no more elastic energy (:func:`_dominates`); and a third path, the
    similarity without a rotation prior and then the modes, replaces the result only if it fits
    nearly undeformed and better (:data:`FREE_SPIN_MARGIN`, :data:`CONGRUENT_ENERGY`).
    ``samples``: a dict the caller keeps to share the farthest-point samples between
    registrations of the same V1 and V2 (filled here; None: not kept).  ``options`` are those of
    :func:`register`.
    """
    samples = {} if samples is None else samples
    paths = coarse_paths(V1, V2, Phi, lam, start, normals, between, samples, **options)
    reg = paths.held if paths.free is None else _kept(paths.held, paths.free, lam, FREE_SPIN_MARGIN,
                                                      CONGRUENT_ENERGY)
    return fine_stage(V1, V2, Phi, lam, replace(reg, iterations=paths.iterations), normals,
                      samples, **options)


@dataclass(frozen=True)
class CoarsePaths:
    """One start's coarse registrations (:func:`coarse_paths`).

    Attributes
    ----------
    held : Registration
        The better fitting (smaller sigma^2) of the two paths, or on a contour the fourth path
        where it dominates them (:func:`_dominates`): what is kept without the third.
    free : Registration or None
        A contour's third path (the similarity without a rotation prior, then the modes),
        continued against the whole contour; None where it is not run.
    iterations : int
        EM iterations of every run.
    """

    held: Registration
    free: Optional[Registration]
    iterations: int


def coarse_paths(V1: np.ndarray, V2: np.ndarray, Phi: np.ndarray, lam: np.ndarray,
                 start: Similarity, normals: Optional[tuple[np.ndarray, np.ndarray]],
                 between: Optional[tuple[np.ndarray, np.ndarray]], samples: dict,
                 third: bool = True, **options) -> CoarsePaths:
    """The coarse stage of :func:`register_vertices` (arguments as there): every EM path from
    ``start`` on at most :data:`COARSE_POINTS` samples of each shape with the exact posterior,
    and for a contour target that is the coarse one the continuation against the whole contour.
    ``third`` False leaves out the third contour path (the registration before it; what
    ``bench/bench_contour_paths.py`` times it against)."""
    X, Z, P, coarse, sigma2 = coarse_inputs(V1, V2, Phi, start, normals, samples, options)
    runs = _two_paths(X, Z, P, lam, start, sigma2, coarse)
    held, free = min(runs[0], runs[2], key=lambda r: r.sigma2), None
    if between is not None and normals is not None and V2.shape[0] <= COARSE_POINTS:
        # Against its vertices alone, a contour registered to another sampling of a contour fits
        # best with vertices facing vertices: the smaller sigma^2 can come from sliding along it
        # (synthetic contour: 0.80 where the truth's sigma^2 is 19 % higher).  So both paths
        # continue against the contour itself, its vertices and the points between them, each with
        # its rotation held (:data:`ONWARD_SPIN`): the slide is undone, the turn kept; and the
        # paths are compared there.  Compared on the vertices, a path slid round the contour can
        # fit 2 % better and be wrong everywhere (a Sunnybrook slice turned 8 degrees, 147 -> 169
        # points: 0.00, the other path 1.00, whose sigma^2 against the contour is 15 % lower).
        dense = dict(coarse, normals=(coarse["normals"][0], np.vstack([normals[1], between[1]])),
                     spin=ONWARD_SPIN)
        contour = np.vstack([Z, between[0]])
        spun = _similarity_first(X, Z, P, lam, start, sigma2, coarse, 0.0) if third else []
        onward = [register(X, contour, P, lam, r.similarity, r.sigma2, r.weights, **dense)
                  for r in [runs[0], runs[2]] + spun[1:]]
        # A continued vertex path keeps the basin its modes chose against the vertices; the
        # similarity-first path run against the contour from the start can avoid it, and
        # replaces it only when better on both of the objective's terms, the fit and the
        # deformation (:func:`_dominates`).
        whole = _similarity_first(X, contour, P, lam, start,
                                  spread_variance(start.apply(X), contour), dense, SPIN_PRIOR)
        runs += spun + onward + whole
        held = min(onward[0], onward[1], key=lambda r: r.sigma2)
        held = whole[1] if _dominates(whole[1], held, lam) else held
        free = onward[2] if third else None
    return CoarsePaths(held, free, sum(r.iterations for r in runs))


def coarse_inputs(V1: np.ndarray, V2: np.ndarray, Phi: np.ndarray, start: Similarity,
                  normals: Optional[tuple[np.ndarray, np.ndarray]], samples: dict,
                  options: dict) -> tuple:
    """What every coarse EM path from ``start`` runs on (arguments as for
    :func:`register_vertices`): the samples' points X and Z (:data:`COARSE_POINTS` of each shape
    at most) and basis P, :func:`register`'s options with the exact posterior and the samples'
    normals, and CPD's start sigma^2 from ``start`` (:func:`spread_variance`)."""
    c1, c2 = _shared_samples(samples, V1, V2, COARSE_POINTS)
    X, Z = V1[c1], V2[c2]
    coarse = dict(options, neighbours=None, normals=_picked(normals, c1, c2))
    return X, Z, Phi[c1], coarse, spread_variance(start.apply(X), Z)


def fine_stage(V1: np.ndarray, V2: np.ndarray, Phi: np.ndarray, lam: np.ndarray,
               reg: Registration, normals: Optional[tuple[np.ndarray, np.ndarray]], samples: dict,
               **options) -> Registration:
    """The end of :func:`register_vertices` from the kept coarse registration ``reg``: shapes of
    more than :data:`COARSE_POINTS` vertices continue on :data:`FIT_POINTS` samples with the
    truncated posterior, and every source vertex moves by the fitted field (iterations added)."""
    iterations = reg.iterations
    if max(V1.shape[0], V2.shape[0]) > COARSE_POINTS:
        f1, f2 = _shared_samples(samples, V1, V2, FIT_POINTS)
        reg = register(V1[f1], V2[f2], Phi[f1], lam, reg.similarity, reg.sigma2, reg.weights,
                       **dict(options, normals=_picked(normals, f1, f2)))
        iterations += reg.iterations
    return replace(reg, positions=reg.similarity.apply(displaced(V1, Phi, reg.weights)),
                   iterations=iterations)


def _picked(normals: Optional[tuple[np.ndarray, np.ndarray]], a, b) -> Optional[tuple]:
    """The normals of the rows ``a`` of the source and ``b`` of the target (None: None)."""
    return None if normals is None else (normals[0][a], normals[1][b])


def _two_paths(X: np.ndarray, Z: np.ndarray, Phi: np.ndarray, lam: np.ndarray, start: Similarity,
               sigma2: float, options: dict) -> list[Registration]:
    """The two EM paths from ``start`` at the variance ``sigma2`` (exact posterior): the modes free
    from the first step, the similarity alone under the rotation prior (:data:`SPIN_PRIOR`), and
    the modes released from that one's end; returned as [free, similarity only, released]."""
    # Free modes let a near-circular contour slide round before the rotation has settled
    # (Sunnybrook HF slice 3: 0.67, staged 0.97); a similarity alone can lock into the wrong spin
    # of a twisted ventricle (CAP ED -> ES: staged 0.38, free 0.53).  Both are local optima of one
    # model, so the better fit, the smaller final sigma^2, is kept (on the nine small bench cases
    # it kept the more precise path every time the two differed).
    direct = register(X, Z, Phi, lam, start, sigma2, **options)
    return [direct] + _similarity_first(X, Z, Phi, lam, start, sigma2, options, SPIN_PRIOR)


def _similarity_first(X: np.ndarray, Z: np.ndarray, Phi: np.ndarray, lam: np.ndarray,
                      start: Similarity, sigma2: float, options: dict,
                      spin: float) -> list[Registration]:
    """The similarity alone from ``start`` at ``sigma2`` under a rotation prior of concentration
    ``spin`` (0: none), and the modes released from its end: [similarity only, released]."""
    pre = register(X, Z, Phi[:, :, :0], lam[:0], start, sigma2, **dict(options, spin=spin))
    return [pre, register(X, Z, Phi, lam, pre.similarity, pre.sigma2, **options)]


def _dominates(a: Registration, b: Registration, lam: np.ndarray) -> bool:
    """Whether ``a`` fits better than ``b`` (a smaller sigma^2) with no more elastic energy
    (:func:`elastic_energy`; ``lam`` the modes' relative eigenvalues): better on both terms of the
    registration's objective, the data's and the prior's."""
    return a.sigma2 < b.sigma2 and elastic_energy(a, lam) <= elastic_energy(b, lam)


def _kept(held: Registration, free: Registration, lam: np.ndarray, margin: float,
          energy: float) -> Registration:
    """``free`` (the path without a rotation prior) when its elastic energy w^T Lambda w
    (``lam`` (r,) the modes' eigenvalues over the lowest elastic one) is below ``energy``
    (normalised units^2) and its sigma^2 below (1 - ``margin``) of ``held``'s, else ``held``."""
    congruent = elastic_energy(free, lam) < energy
    return free if congruent and free.sigma2 < (1.0 - margin) * held.sigma2 else held


def elastic_energy(reg: Registration, lam: np.ndarray) -> float:
    """The elastic energy w^T Lambda w of a registration's modal amplitudes (``lam`` (r,) the
    modes' eigenvalues over the lowest elastic one; normalised units^2): the prior's quadratic
    form, what :data:`CONGRUENT_ENERGY` bounds."""
    return float(reg.weights @ (lam * reg.weights))


def _samples(points: np.ndarray, m: int):
    """All rows (a slice) when there are at most m, else a farthest-point sample of m."""
    return slice(None) if points.shape[0] <= m else farthest_point_sample(points, m)


def _shared_samples(samples: dict, V1: np.ndarray, V2: np.ndarray, m: int) -> tuple:
    """:func:`_samples` of V1 and of V2 with m points each, taken from ``samples`` (keyed by m)
    when an earlier registration of the same shapes drew them, else drawn and kept there."""
    if m not in samples:
        samples[m] = (_samples(V1, m), _samples(V2, m))
    return samples[m]
