"""Vibration modes: the generalized symmetric eigenproblem K Phi = M Phi Omega, M-orthonormal."""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Optional

import numpy as np
from scipy.linalg import eigh, qr, solve_triangular
from scipy.linalg.lapack import dormqr, dstein, dsterf, dsytrd, dsytrd_lwork
from scipy.sparse import coo_matrix, csc_matrix, csr_matrix, identity, kron
from scipy.sparse.linalg import LinearOperator, eigsh, splu
from scipy.spatial import cKDTree

from ..errors import ModalMorphError
from .gaussian import basis_mass, basis_stiffness, gaussian_matrix
from ..materials import Material
from .reduced import farthest_point_sample
from .rigid import rigid_basis, rigid_fields

#: Relative cut-off on the Gaussian-basis mass spectrum: basis directions whose mass is below this
#: fraction of the largest carry fields that double precision cannot resolve, and are dropped.
MASS_RCOND = 1e-10

#: Above this many degrees of freedom, and when fewer than a quarter of the modes are asked for,
#: the axial model uses sparse shift-invert Lanczos instead of a dense solve.
DENSE_DOF_LIMIT = 3000
#: Above this many nodes the sparse axial modes are Rayleigh-Ritz approximations in a
#: partition-of-unity basis (see :func:`pu_basis`) rather than exact shift-invert Lanczos.
RITZ_NODE_LIMIT = 5000
#: Coarse nodes of the Ritz basis and their support radius (a multiple of their median spacing).
#: Measured on a 10,000-vertex surface against the exact 80 modes: 400 nodes give eigenvalues 1.0
#: to 8.5 % high; 800 nodes 0.6 to 2.6 % at four times the cost; radius 1.5 spacings is worse.
RITZ_NODES = 400
RITZ_RADIUS = 2.0


@dataclass(frozen=True)
class Modes:
    """Modes of one model, ascending.

    Attributes
    ----------
    values : (r,) array
        Eigenvalues omega^2, s^-2 for the model built on normalised coordinates.
    vectors : (n, dim, r) array
        Nodal displacement of every mode, M-orthonormal (Phi^T M Phi = I).
    rigid_fields : (n dim, 3 or 6) array
        Orthonormal rigid-body fields of the nodes (:func:`rigid_fields`), node-major rows.
    rigid : (r,) bool array
        The rigid-body modes: exact by construction for Sclaroff's element (see
        :func:`gaussian_modes`), read from the spectrum for the bar truss (see
        :func:`classify_rigid`).
    info : dict
        Solver, basis size, zero-energy mode count.
    coefficients : (dim m, r) array or None
        Sclaroff element only (when asked for, see :func:`gaussian_modes`): the Gaussian part of
        every mode (component-major), so that u(X) = r(X) + sum_k c_k g_k(X) interpolates it
        anywhere (see :mod:`modalmorph.fem.reduced`).
    rigid_coefficients : (3 or 6, r) array or None
        Sclaroff element only (with ``coefficients``): the rigid part r(X) of every mode over
        :func:`rigid_basis` about the nodes' centroid (non-zero for the rigid modes only).
    """

    values: np.ndarray
    vectors: np.ndarray
    rigid_fields: np.ndarray
    rigid: np.ndarray
    info: dict = field(default_factory=dict)
    coefficients: Optional[np.ndarray] = None
    rigid_coefficients: Optional[np.ndarray] = None

    @cached_property
    def rigid_fraction(self) -> np.ndarray:
        """(r,) share of each mode's nodal displacement (Euclidean) lying in the rigid-body fields
        (:func:`rigid_share`), computed on first use: no stage of a morph reads it, and over every
        mode it took 0.5-0.7 ms per 120-node model (more than its classification needs, see
        :func:`classify_rigid`)."""
        return rigid_share(self.rigid_fields, self.vectors)

    @property
    def count(self) -> int:
        """Number of modes."""
        return int(self.values.size)

    @property
    def elastic(self) -> np.ndarray:
        """Indices of the non-rigid modes, ascending."""
        return np.flatnonzero(~self.rigid)

    def matrix(self, r: int | None = None) -> np.ndarray:
        """The first r modes as an (n dim, r) matrix, node-major rows."""
        r = self.count if r is None else r
        n, dim, _ = self.vectors.shape
        return self.vectors[:, :, :r].reshape(n * dim, r)


def rigid_share(q: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Euclidean share (r,) of each mode's nodal displacement (n, dim, r) lying in the span of the
    orthonormal rigid fields q (n dim, 3 or 6), as :func:`rigid_fields` gives them."""
    n, dim, r = vectors.shape
    flat = vectors.reshape(n * dim, r)
    norms = np.sum(flat ** 2, axis=0)
    return np.sum((q.T @ flat) ** 2, axis=0) / np.where(norms > 0, norms, 1.0)


def classify_rigid(q: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Which modes (n, dim, r) count as rigid, (r,) bool, for the orthonormal rigid fields q of
    their nodes (:func:`rigid_fields`).

    The rigid modes are the 3 (2D) or 6 (3D) modes, among the lowest twice as many, with the largest
    rigid share (the Euclidean share of the mode's nodal displacement in q; only those lowest
    modes' shares are computed).  Used for the bar truss, whose rigid motions are exact
    zero-energy modes but come out of the eigensolver mixed among themselves with eigenvalues at
    rounding level.  (Sclaroff's element has its rigid modes by construction, see
    :func:`gaussian_modes`; the literal element, without them, has no zero-energy mode at all:
    :func:`literal_gaussian_modes`.)
    """
    n, dim, r = vectors.shape
    n_rigid = 3 if dim == 2 else 6
    rigid = np.zeros(r, dtype=bool)
    low = min(r, 2 * n_rigid)
    frac = rigid_share(q, vectors[:, :, :low])
    rigid[np.argsort(-frac, kind="stable")[:min(n_rigid, max(r - 1, 0))]] = True
    return rigid


#: Eigenvalues within this fraction of the largest of zero are rounding of zero-energy modes and
#: are set to exactly 0; a more negative one means the stiffness is not positive semi-definite
#: and is refused (:func:`zero_rounding`).
ZERO_RTOL = 1e-9


def zero_rounding(values: np.ndarray, floor: float = 0.0) -> np.ndarray:
    """Eigenvalues with the rounding of zero-energy modes (|lambda| <= :data:`ZERO_RTOL` x the
    largest) set to exactly 0.

    ``floor``: a lower bound of the problem's largest eigenvalue (a diagonal entry's Rayleigh
    quotient), for a solve of its lowest modes only: there the largest computed can itself be
    rounding (a truss with more mechanisms than modes asked for, as bars on a voxel-face surface:
    all of them about 1e-9, one of them negative), and it would make that rounding look like a
    negative-energy mode.

    Raises
    ------
    ModalMorphError
        If an eigenvalue is more negative than that: the model would have a mode of negative
        energy, which grows without bound under the dynamics.
    """
    scale = max(float(np.abs(values).max()), float(floor), np.finfo(float).tiny)
    if np.any(values < -ZERO_RTOL * scale):
        raise ModalMorphError(f"the model has a negative-energy mode (eigenvalue {values.min():.3g} "
                              f"against a largest {scale:.3g}); the stiffness is not positive "
                              "semi-definite (check for near-duplicate points or change sigma)")
    return np.where(np.abs(values) <= ZERO_RTOL * scale, 0.0, values)


def _finish(points: np.ndarray, values: np.ndarray, vectors: np.ndarray, info: dict,
            floor: float = 0.0) -> Modes:
    order = np.argsort(values, kind="stable")
    values, vectors = values[order], vectors[:, :, order]
    if not (np.all(np.isfinite(values)) and np.all(np.isfinite(vectors))):
        raise ModalMorphError("the eigensolver returned non-finite modes; the model is degenerate "
                              "(check for near-duplicate points or change sigma)")
    values = zero_rounding(values, floor)
    q = rigid_fields(points)
    rigid = classify_rigid(q, vectors)
    info = dict(info, zero_energy_modes=int(np.count_nonzero(values == 0.0)),
                rigid_modes=np.flatnonzero(rigid).tolist())
    return Modes(values=values, vectors=vectors, rigid_fields=q, rigid=rigid, info=info)


def _basis_reduction(points: np.ndarray, sigma: float, material: Material) -> tuple[np.ndarray, np.ndarray]:
    """T (m, r0): the Ms-orthonormal Ritz basis of the resolvable Gaussian fields of one
    component (columns of Ms's eigenvectors with mass above :data:`MASS_RCOND` of the largest,
    over the square root of that mass), so that B = I_dim kron T; and the projected stiffness
    A = B^T Ks B (dim r0, dim r0), exactly symmetric.

    A is formed block by block, A_ab = T^T Ks_ab T for a <= b and A_ba = A_ab^T (Ks is
    symmetric): the products with the zero-padded B cost 2 dim^2 / (dim + 1) times as many
    operations (4.5 in 3D).

    Ms's eigenvectors are scipy's default (MRRR, syevr): the small-mass directions kept are
    resolved only to rounding and the model inherits it (with divide and conquer instead, the
    constrained eigenvalues moved by up to 1e-7 relative on the bench cases).
    """
    m, dim = points.shape
    # Ms is exactly symmetric: its transpose is a column-major view LAPACK may overwrite.
    w, V = eigh(basis_mass(points, sigma, material).T, overwrite_a=True)
    keep = w > MASS_RCOND * w.max()
    T = V[:, keep] / np.sqrt(w[keep])
    r0 = T.shape[1]
    Ks = basis_stiffness(points, sigma, material)
    A = np.empty((dim * r0, dim * r0))
    for a in range(dim):
        left = T.T @ Ks[a * m:(a + 1) * m, a * m:]                  # T^T Ks_ab for b >= a
        for b in range(a, dim):
            block = left[:, (b - a) * m:(b - a + 1) * m] @ T
            if a == b:
                block = (block + block.T) / 2.0
            A[a * r0:(a + 1) * r0, b * r0:(b + 1) * r0] = block
            A[b * r0:(b + 1) * r0, a * r0:(a + 1) * r0] = block.T
    return T, A


def lowest_eigh(A: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``count`` lowest eigenpairs (ascending; eigenvectors orthonormal columns) of the
    symmetric A, read from its lower triangle, for ``count`` < A's size.

    LAPACK's steps one by one: Householder tridiagonalisation (sytrd), every eigenvalue of the
    tridiagonal by the root-free QR iteration (sterf, O(n^2)), the wanted eigenvectors by inverse
    iteration (stein) and the reflectors applied back (ormqr).  ``scipy.linalg.eigh`` with
    ``subset_by_index`` (syevr or syevx) finds the wanted eigenvalues by bisection (stebz)
    instead: 3.0 ms for 38 of 324 rows, where sterf takes 1.4 ms for all of them.  On the
    Sclaroff targets (24 modes of 246-315 rows) this takes 15-25 % less time than
    ``eigh(driver='evr')`` on both numpy/scipy stacks, eigenvalues within 2e-14 relative.  Where
    a step reports a failure (an eigenvector that did not converge), eigh's result is returned.
    """
    n = A.shape[0]
    c, d, e, tau, info = dsytrd(A, lower=1, lwork=int(dsytrd_lwork(n, lower=1)[0]))
    values, info_values = dsterf(d, e)
    if info or info_values:
        return eigh(A, subset_by_index=[0, count - 1])
    # One block (isplit = n): a zero off-diagonal entry only makes inverse iteration's vector
    # vanish outside its own block; clusters are reorthogonalised as LAPACK does within a block.
    block = np.ones(n, dtype=np.int32)
    split = np.zeros(n, dtype=np.int32)
    split[0] = n
    Y, info = dstein(d, e, values[:count], block, split)
    if info:
        return eigh(A, subset_by_index=[0, count - 1])
    Y[1:] = _reflect(c[1:, :-1], tau, Y[1:], "N")             # Q = H(1) ... H(n-1), rows 2..n
    return values[:count], Y


def _per_component(T: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """(dim, p, r): T Z_a for every component block Z_a (r0 rows) of Z (dim r0, r), i.e. the
    product (I_dim kron T) Z without forming the block-diagonal matrix; T is (p, r0)."""
    return T @ Z.reshape(-1, T.shape[1], Z.shape[1])


def _complement(C: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Householder QR of C^T with column pivoting, for a short wide C (k, N): the reflectors
    (h, tau) of the orthogonal Q (N, N) in LAPACK's format, and the rank of C.

    Q's last N - rank columns are an orthonormal basis of C's null space (the first ones span
    its rows).  The rank counts the |R_ii| above max |R_ii| x max(k, N) x eps, the tolerance of
    ``scipy.linalg.null_space`` on the singular values (the pivoted QR reveals the rank of k = 3
    or 6 rows as well).
    """
    (h, tau), r, _ = qr(C.T, mode="raw", pivoting=True)
    d = np.abs(np.diag(r))
    tol = d.max(initial=0.0) * max(C.shape) * np.finfo(float).eps
    return h, tau, int(np.count_nonzero(d > tol))


def _reflect(h: np.ndarray, tau: np.ndarray, X: np.ndarray, trans: str) -> np.ndarray:
    """Q X (``trans='N'``) or Q^T X (``'T'``) for the Q of :func:`_complement`, by LAPACK's dormqr.

    The k reflectors are applied to X's columns in O(N k) each: forming Q and multiplying
    would cost O(N^2) per column.
    """
    lwork = int(dormqr("L", trans, h, tau, X, -1)[1][0])     # workspace query
    return dormqr("L", trans, h, tau, X, lwork)[0]


def rigid_mass(points: np.ndarray, sigma: float, material: Material) -> float:
    """Mass per node of the rigid part, m_node = rho (pi sigma^2)^(n/2) (kg for unit lengths): the
    mass of one basis function, Ms_kk.  The rigid modes are M-normalised with this lumped nodal
    mass; it only scales their modal coordinates, which no output depends on (their eigenvalue is
    0, and the modal target is fitted to the same vectors)."""
    return float(material.rho * (np.pi * sigma * sigma) ** (points.shape[1] / 2.0))


@dataclass(frozen=True)
class GaussianProblem:
    """The elastic eigenproblem of Sclaroff's element with exact rigid modes, before its solve
    (:func:`gaussian_problem`): what :func:`gaussian_modes` needs for any number of modes, so a
    model solved for its lowest modes can be solved for all of them without building it again.

    Attributes
    ----------
    T : (m, r0) array
        The Ms-orthonormal Ritz basis of one component (:func:`_basis_reduction`).
    GT : (m, r0) array
        The basis fields' values at the nodes, G T.
    h, tau : arrays
        The reflectors of the rigid constraint's QR (:func:`_complement`).
    rank : int
        The constraint's rank: Q's first ``rank`` columns span it, the others its null space.
    restricted : (dim r0 - rank, dim r0 - rank) array
        The projected stiffness on that null space (the eigenproblem's matrix; never overwritten).
    R : (m dim, 3 or 6) array
        The rigid basis about the nodes' centroid, node-major (:func:`rigid_basis`).
    """

    T: np.ndarray
    GT: np.ndarray
    h: np.ndarray
    tau: np.ndarray
    rank: int
    restricted: np.ndarray
    R: np.ndarray


def gaussian_problem(points: np.ndarray, sigma: float, material: Material) -> GaussianProblem:
    """Sclaroff's element on ``points`` (m, dim) with width ``sigma`` (same unit) reduced to its
    elastic eigenproblem (see :func:`gaussian_modes` for the construction)."""
    m, dim = points.shape
    T, A = _basis_reduction(points, sigma, material)
    R = rigid_basis(points, points.mean(axis=0))              # node-major (m dim, n_r)
    R_cm = R.reshape(m, dim, -1).transpose(1, 0, 2).reshape(dim * m, -1)   # component-major
    # Elastic directions: Gaussian fields whose nodal values G c have no rigid part, R^T G c = 0;
    # in the reduced basis, c = B y, the null space Nul = Q[:, rank:] of the n_r rows R_a^T G T.
    GT = gaussian_matrix(points, sigma) @ T                   # nodal values of the basis fields
    h, tau, rank = _complement(np.concatenate([R_cm[a * m:(a + 1) * m].T @ GT for a in range(dim)],
                                              axis=1))
    # Nul^T A Nul is the trailing block of Q^T A Q = Q^T (Q^T A)^T (A symmetric), and Nul Y = Q
    # [0; Y]: a few reflections instead of products with a dense Nul (eigh reads one triangle).
    # A is exactly symmetric: A.T, its column-major view, reaches LAPACK without a transposing copy.
    restricted = _reflect(h, tau, _reflect(h, tau, A.T, "T").T, "T")[rank:, rank:]
    return GaussianProblem(T, GT, h, tau, rank, restricted, R)


def gaussian_modes(points: np.ndarray, sigma: float, material: Material,
                   count: int | None = None, coefficients: bool = True,
                   problem: Optional[GaussianProblem] = None) -> Modes:
    """The lowest ``count`` modes (all when None; the rigid ones always, and at least one elastic
    mode) of Sclaroff's element with exact rigid-body modes, with their Gaussian and rigid
    coefficients (``Modes.coefficients``, ``Modes.rigid_coefficients``) unless ``coefficients``
    is False (only the reduced path interpolates the modes off the nodes).  ``problem``: the
    model's :func:`gaussian_problem` when the caller keeps it (built here when None; the same
    modes either way).

    A nodal displacement is split U = R a + U_e: its rigid part (translation and infinitesimal
    rotation about the nodes' centroid, R = :func:`rigid_basis`) and an elastic part with no rigid
    component, R^T U_e = 0 (the Euclidean projection, i.e. equal nodal weights).  The elastic part
    is Sclaroff's Gaussian field, U_e = G c, u_e(X) = sum_k c_k g_k(X); the displacement field is
    u(X) = r(X) + u_e(X).  A rigid field has no strain, so the strain energy is c^T Ks c: every
    rigid motion is an exact zero-energy mode, and an elastic mode has no rigid share.  The mass is
    m_node |a|^2 + c^T Ms c: the rigid part's inertia lumped at the nodes (:func:`rigid_mass`),
    the elastic part's the element's own; the inertial coupling of the two parts is not modelled
    (it would be infinite for the whole-space Gaussian element, whose mass integral of a
    translation diverges).

    The Gaussian part is solved as before in the basis: Ms is diagonalised and its unresolvable
    directions (mass below :data:`MASS_RCOND` of the largest) are dropped (a Rayleigh-Ritz
    reduction onto the fields double precision resolves; neither G^-1 nor Ms^-1 is formed), then
    restricted to the null space of R^T G B.  Modes: the 3 (2D) or 6 (3D) rigid ones first,
    eigenvalue exactly 0, nodal vectors :func:`rigid_fields` over sqrt(m_node); then the elastic
    ones, Phi = G c, ascending, Ms-orthonormal.  Without the rigid part (the element as published,
    :func:`literal_gaussian_modes`) no mode is rigid and the lowest ones mix rigid motion and
    deformation (``bench/bench_rigid.py``).
    """
    m, dim = points.shape
    p = gaussian_problem(points, sigma, material) if problem is None else problem
    T, GT, h, tau, rank, restricted, R = p.T, p.GT, p.h, p.tau, p.rank, p.restricted, p.R
    n_r = R.shape[1]
    size = restricted.shape[0]
    wanted = size if count is None else int(min(max(count - n_r, 1), size))
    # Every mode: divide and conquer (syevd), 8-17 % less time than the default MRRR (syevr) at
    # 250-350 rows on both numpy/scipy stacks; a subset: lowest_eigh.
    values, Y = (eigh(restricted, driver="evd") if wanted == size
                 else lowest_eigh(np.asfortranarray(restricted), wanted))
    values = zero_rounding(values, float(np.max(np.diag(restricted))) if size else 0.0)
    padded = np.zeros((rank + Y.shape[0], values.size), order="F")     # [0; Y], column-major
    padded[rank:] = Y
    Z = _reflect(h, tau, padded, "N")
    elastic = _per_component(GT, Z).transpose(1, 0, 2)
    Q, tri = np.linalg.qr(R)
    mass = rigid_mass(points, sigma, material)
    rigid_vectors = (Q / np.sqrt(mass)).reshape(m, dim, n_r)
    vectors = np.concatenate([rigid_vectors, elastic], axis=2)
    all_values = np.concatenate([np.zeros(n_r), values])
    if not (np.all(np.isfinite(all_values)) and np.all(np.isfinite(vectors))):
        raise ModalMorphError("the eigensolver returned non-finite modes; the model is degenerate "
                              "(check for near-duplicate points or change sigma)")
    rigid = np.arange(all_values.size) < n_r
    info = dict(solver="dense eigh in the Gaussian basis, exact rigid modes", basis_size=m,
                basis_kept=int(T.shape[1]), zero_energy_modes=n_r,
                rigid_modes=list(range(n_r)))
    # Q is rigid_fields(points).
    modes = Modes(values=all_values, vectors=vectors, rigid_fields=Q, rigid=rigid, info=info)
    if not coefficients:
        return modes
    coeffs = _per_component(T, Z).reshape(dim * m, -1)
    rigid_coeffs = np.zeros((n_r, n_r + values.size))
    rigid_coeffs[:, :n_r] = solve_triangular(tri, np.eye(n_r)) / np.sqrt(mass)
    return replace(modes, coefficients=np.concatenate([np.zeros((dim * m, n_r)), coeffs], axis=1),
                   rigid_coefficients=rigid_coeffs)


def literal_gaussian_modes(points: np.ndarray, sigma: float, material: Material,
                           count: int | None = None) -> Modes:
    """The lowest ``count`` modes (all when None) of Sclaroff's element as published (no rigid
    part), for comparison only.

    Same basis reduction as :func:`gaussian_modes` without the rigid modes and the constraint
    on the elastic part; the "rigid" modes are then read from the spectrum (:func:`classify_rigid`).
    Measured (``bench/bench_rigid.py``): no zero eigenvalue (the lowest are 0.34-0.76 x the first
    mode classed elastic), a translation split over two modes (40 % / 39 % of their displacement
    on the synthetic test contour, the second one classed elastic), the rotation mode 81-97 %
    rigid.  The engine does not use it
    (``bench/bench_rigid.py`` compares the two).
    """
    T, A = _basis_reduction(points, sigma, material)
    size = A.shape[0]
    wanted = size if count is None else int(min(max(count, 1), size))
    values, Y = eigh(A, subset_by_index=None if wanted == size else [0, wanted - 1])
    coeffs = _per_component(T, Y).reshape(-1, values.size)
    nodal = _per_component(gaussian_matrix(points, sigma) @ T, Y).transpose(1, 0, 2)
    modes = _finish(points, values, nodal,
                    dict(solver="dense eigh in the Gaussian basis (literal element)",
                         basis_size=points.shape[0], basis_kept=int(T.shape[1])))
    order = np.argsort(values, kind="stable")
    return replace(modes, coefficients=coeffs[:, order])


def pu_weights(points: np.ndarray, nodes: int = RITZ_NODES, radius: float = RITZ_RADIUS) -> csr_matrix:
    """Scalar smooth basis functions (n, (dim + 1) m) for Rayleigh-Ritz: column (dim + 1) c + f.

    m farthest-point nodes c carry Wendland weights w_c(X) = phi(|X - c| / r), phi(s) =
    (1 - s)^4 (4 s + 1), normalised to a partition of unity, each times 1 (f = 0) and the offset
    (X - c)_f / h (f = 1..dim; h the nodes' median spacing, r = radius h).  Every affine field is
    in the span; without the linear terms the bending of a curved truss locks (Ritz eigenvalues 8
    to 54 % high with 800 nodes at 10,000 vertices).
    """
    n, dim = points.shape
    centres = points[farthest_point_sample(points, nodes)]
    m = centres.shape[0]
    h = float(np.median(cKDTree(centres).query(centres, k=2)[0][:, 1]))
    reach = radius * h
    D = cKDTree(points).sparse_distance_matrix(cKDTree(centres), reach, output_type="coo_matrix")
    s = D.data / reach
    w = (1.0 - s) ** 4 * (4.0 * s + 1.0)
    total = np.bincount(D.row, weights=w, minlength=n)
    if np.any(total <= 0):
        raise ModalMorphError("the Ritz basis leaves vertices uncovered; the points are too uneven")
    w = w / total[D.row]
    vals = [w] + [w * (points[D.row, f] - centres[D.col, f]) / h for f in range(dim)]
    cols = [D.col * (dim + 1) + f for f in range(dim + 1)]
    return coo_matrix((np.concatenate(vals), (np.tile(D.row, dim + 1), np.concatenate(cols))),
                      shape=(n, m * (dim + 1))).tocsr()


def pu_basis(points: np.ndarray, nodes: int = RITZ_NODES, radius: float = RITZ_RADIUS) -> csr_matrix:
    """The vector basis (n dim, (dim + 1) dim m) of :func:`pu_weights`, each scalar function per
    component: W kron I_dim, node-major rows, columns ((dim + 1) c + f) dim + a."""
    return kron(pu_weights(points, nodes, radius), identity(points.shape[1]), format="csr")


def project(W: csr_matrix, A, dim: int) -> csc_matrix:
    """(W kron I_dim)^T A (W kron I_dim), symmetrised, for a symmetric A with node-major dof.

    Computed per component block, W^T A[a::dim, b::dim] W (the blocks below the diagonal by
    symmetry, equal diagonal blocks once): the full product repeats every scalar product dim
    times, and this takes about half its time on 100,000-vertex trusses.
    """
    A = A.tocsr()
    Wt = W.T.tocsr()
    first = A[0::dim, 0::dim]
    diagonal = None                                     # W^T A[0::dim, 0::dim] W, once computed
    rows, cols, vals = [], [], []
    for a in range(dim):
        for b in range(a, dim):
            block = first if a == b == 0 else A[a::dim, b::dim]
            if block.nnz == 0:
                continue
            if a == b and diagonal is not None and (block != first).nnz == 0:
                product = diagonal
            else:
                product = (Wt @ (block @ W)).tocoo()
                if a == b == 0:
                    diagonal = product
            rows.append(product.row * dim + a)
            cols.append(product.col * dim + b)
            vals.append(product.data)
            if a != b:
                rows.append(product.col * dim + b)
                cols.append(product.row * dim + a)
                vals.append(product.data)
    size = W.shape[1] * dim
    R = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                   shape=(size, size)).tocsc()
    return (R + R.T) / 2.0


def _shift_invert(K, M, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Lowest ``count`` eigenpairs of sparse K x = lambda M x by shift-invert Lanczos about a small
    negative shift (K - shift M positive definite with the rigid modes), SuperLU with MMD on
    A^T + A and diagonal pivoting; eigenvectors M-normalised."""
    N = K.shape[0]
    shift = -1e-6 * float(K.diagonal().mean() / M.diagonal().mean())
    lu = splu((K - shift * M).tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0)
    inverse = LinearOperator((N, N), matvec=lu.solve, dtype=np.float64)
    # A fixed start vector: ARPACK's default is random, which made results differ run to run.
    start = np.random.default_rng(0).standard_normal(N)
    values, vecs = eigsh(K, k=count, M=M, sigma=shift, which="LM", OPinv=inverse, v0=start)
    norms = np.einsum("ij,ij->j", vecs, M @ vecs)
    if not np.all(norms > 0):
        raise ModalMorphError("the mass matrix is not positive definite on the modes found (a Ritz "
                              "basis with too few vertices per node is nearly dependent)")
    return values, vecs / np.sqrt(norms)


def truss_modes(points: np.ndarray, K, M, count: int | None = None, dense: bool = False) -> Modes:
    """The lowest ``count`` modes (all when None) of sparse stiffness K and mass M on ``points``.

    Dense ``eigh`` (only the ``count`` lowest eigenvectors) for small models or when ``dense`` is
    set (the dense path); for large ones asking for a small share of the modes, sparse
    shift-invert Lanczos (``eigsh`` about a small negative shift, so K - shift M is positive
    definite even with the rigid modes) with SuperLU's sparse LU factorisation, ordered by minimum
    degree on the symmetric pattern and pivoting on the diagonal (K - shift M is symmetric positive
    definite): on a 10,000-vertex surface this halves the fill (18 M against 44 M non-zeros) and
    the factorisation time of the default column ordering.

    Beyond :data:`RITZ_NODE_LIMIT` nodes the factorisation's fill and the Lanczos solves grow
    past a minute per shape (30 s at 10,000 vertices; pyamg-preconditioned LOBPCG did not
    converge in 40 iterations there), so the modes are Rayleigh-Ritz approximations of the full
    truss: K and M projected onto :func:`pu_basis` (:func:`project`) (every vertex stays a node), the small sparse
    problem solved by shift-invert Lanczos.  Ritz eigenvalues are upper bounds of the truss's.
    """
    n, dim = points.shape
    N = n * dim
    count = N if count is None else int(min(max(count, 1), N))
    floor = _diagonal_quotient(K, M)
    if dense or N <= DENSE_DOF_LIMIT or count > N // 4:
        subset = None if count == N else [0, count - 1]
        # Column-major copies that LAPACK overwrites: no second, transposing copy of each
        # (1.5-1.8 ms of a 15 ms solve at 300 rows).
        values, vecs = eigh(K.toarray(order="F"), M.toarray(order="F"), subset_by_index=subset,
                            overwrite_a=True, overwrite_b=True)
        solver = "dense eigh"
    elif n <= RITZ_NODE_LIMIT:
        values, vecs = _shift_invert(K, M, count)
        solver = "sparse shift-invert eigsh (SuperLU, MMD on A^T + A)"
    else:
        W = pu_weights(points)
        size = W.shape[1] * dim
        values, Y = _shift_invert(project(W, K, dim), project(W, M, dim), min(count, size // 4))
        vectors = np.stack([W @ Y[a::dim] for a in range(dim)], axis=1)
        return _finish(points, values, vectors, dict(
            solver=f"Rayleigh-Ritz on a {size}-function partition-of-unity basis, shift-invert eigsh",
            dof=N), floor)
    return _finish(points, values, vecs.reshape(n, dim, -1), dict(solver=solver, dof=N), floor)


def _diagonal_quotient(K, M) -> float:
    """max_i K_ii / M_ii over the degrees of freedom with mass (sparse K, M): the Rayleigh
    quotient of a unit vector, a lower bound of the pencil's largest eigenvalue (see
    :func:`zero_rounding`)."""
    k, m = K.diagonal(), M.diagonal()
    mass = m > 0
    return float(np.max(k[mass] / m[mass])) if np.any(mass) else 0.0
