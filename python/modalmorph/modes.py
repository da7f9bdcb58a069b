"""Vibration modes: the generalized symmetric eigenproblem K Phi = M Phi Omega, M-orthonormal."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np
from scipy.linalg import eigh
from scipy.sparse.linalg import LinearOperator, eigsh, splu

from .axial import bar_matrices
from .errors import ModalMorphError
from .gaussian import basis_mass, basis_stiffness, gaussian_matrix
from .materials import Material

#: Relative cut-off on the Gaussian-basis mass spectrum: basis directions whose mass is below this
#: fraction of the largest carry fields that double precision cannot resolve, and are dropped.
MASS_RCOND = 1e-10

#: Above this many degrees of freedom, and when fewer than a quarter of the modes are asked for,
#: the axial model uses sparse shift-invert Lanczos instead of a dense solve.
DENSE_DOF_LIMIT = 3000


@dataclass(frozen=True)
class Modes:
    """Modes of one model, ascending.

    Attributes
    ----------
    values : (r,) array
        Eigenvalues omega^2, s^-2 for the model built on normalised coordinates.
    vectors : (n, dim, r) array
        Nodal displacement of every mode, M-orthonormal (Phi^T M Phi = I).
    rigid_fraction : (r,) array
        Share of each mode's nodal displacement (Euclidean) lying in the rigid-body fields.
    rigid : (r,) bool array
        The (near-)rigid modes, read from the spectrum (see :func:`classify_rigid`).
    info : dict
        Solver, basis size, zero-energy mode count.
    coefficients : (dim m, r) array or None
        Sclaroff element only: every mode in the Gaussian basis (component-major), so that
        u(X) = sum_k c_k g_k(X) interpolates it anywhere (see :mod:`modalmorph.reduced`).
    """

    values: np.ndarray
    vectors: np.ndarray
    rigid_fraction: np.ndarray
    rigid: np.ndarray
    info: dict = field(default_factory=dict)
    coefficients: Optional[np.ndarray] = None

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


def rigid_fields(points: np.ndarray) -> np.ndarray:
    """Orthonormal basis (n dim, 3 or 6) of rigid translations and small rotations, node-major."""
    n, dim = points.shape
    c = points - points.mean(axis=0)
    fields = [np.tile(np.eye(dim)[a], n) for a in range(dim)]
    if dim == 2:
        fields.append(np.column_stack([-c[:, 1], c[:, 0]]).ravel())
    else:
        for axis in np.eye(3):
            fields.append(np.cross(axis, c).ravel())
    q, _ = np.linalg.qr(np.column_stack(fields))
    return q


def classify_rigid(points: np.ndarray, values: np.ndarray, vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rigid share of each mode and which modes count as rigid.

    The rigid modes are the 3 (2D) or 6 (3D) modes, among the lowest twice as many, with the largest
    rigid share.  Exact zero eigenvalues are not assumed: the Gaussian element's near-rigid modes
    have small positive energy, and in 2D its in-plane rotation mixes with deformation.
    """
    n, dim, r = vectors.shape
    q = rigid_fields(points)
    flat = vectors.reshape(n * dim, r)
    norms = np.sum(flat ** 2, axis=0)
    frac = np.sum((q.T @ flat) ** 2, axis=0) / np.where(norms > 0, norms, 1.0)
    n_rigid = 3 if dim == 2 else 6
    rigid = np.zeros(r, dtype=bool)
    low = min(r, 2 * n_rigid)
    rigid[np.argsort(-frac[:low], kind="stable")[:min(n_rigid, max(r - 1, 0))]] = True
    return frac, rigid


def _finish(points: np.ndarray, values: np.ndarray, vectors: np.ndarray, info: dict,
            coefficients: Optional[np.ndarray] = None) -> Modes:
    order = np.argsort(values, kind="stable")
    values, vectors = values[order], vectors[:, :, order]
    if coefficients is not None:
        coefficients = coefficients[:, order]
    if not (np.all(np.isfinite(values)) and np.all(np.isfinite(vectors))):
        raise ModalMorphError("the eigensolver returned non-finite modes; the model is degenerate "
                              "(check for near-duplicate points or change sigma)")
    scale = max(float(np.abs(values).max()), np.finfo(float).tiny)
    values = np.where(np.abs(values) < 1e-12 * scale, 0.0, values)
    frac, rigid = classify_rigid(points, values, vectors)
    info = dict(info, zero_energy_modes=int(np.count_nonzero(values <= 1e-9 * scale)),
                rigid_modes=np.flatnonzero(rigid).tolist())
    return Modes(values=values, vectors=vectors, rigid_fraction=frac, rigid=rigid, info=info,
                 coefficients=coefficients)


def gaussian_modes(points: np.ndarray, sigma: float, material: Material) -> Modes:
    """Modes of Sclaroff's element, solved in the Gaussian basis and mapped back (Phi = G Psi).

    The basis mass Ms is diagonalised and its unresolvable directions (mass below
    :data:`MASS_RCOND` of the largest) are dropped: a Rayleigh-Ritz reduction onto the fields the
    element can represent in double precision.  The remaining problem is a standard symmetric one,
    so neither G^-1 nor Ms^-1 is ever formed.  The model has dim x (kept basis size) modes.
    """
    m, dim = points.shape
    w, V = eigh(basis_mass(points, sigma, material))
    keep = w > MASS_RCOND * w.max()
    T = V[:, keep] / np.sqrt(w[keep])
    r0 = T.shape[1]
    Ks = basis_stiffness(points, sigma, material)
    B = np.zeros((dim * m, dim * r0))
    for a in range(dim):
        B[a * m:(a + 1) * m, a * r0:(a + 1) * r0] = T
    A = B.T @ Ks @ B
    values, Y = eigh((A + A.T) / 2.0)
    coeffs = B @ Y                                   # Gaussian-basis coefficients, component-major
    G = gaussian_matrix(points, sigma)
    vectors = np.stack([G @ coeffs[a * m:(a + 1) * m] for a in range(dim)], axis=1)
    return _finish(points, values, vectors,
                   dict(solver="dense eigh in the Gaussian basis", basis_size=m, basis_kept=int(r0)),
                   coefficients=coeffs)


def axial_modes(points: np.ndarray, edges: np.ndarray, material: Material, mass: str = "consistent",
                count: int | None = None) -> Modes:
    """The lowest ``count`` modes (all when None) of a truss of bars along ``edges``.

    Dense ``eigh`` for small models; for large ones asking for a small share of the modes, sparse
    shift-invert Lanczos (``eigsh`` about a small negative shift, so K - shift M is positive
    definite even with the rigid modes) with SuperLU's sparse LU factorisation, ordered by minimum
    degree on the symmetric pattern and pivoting on the diagonal (K - shift M is symmetric positive
    definite): on a 10,000-vertex surface this halves the fill (18 M against 44 M non-zeros) and
    the factorisation time of the default column ordering.
    """
    n, dim = points.shape
    K, M = bar_matrices(points, edges, material, mass)
    N = n * dim
    count = N if count is None else int(min(max(count, 1), N))
    if N <= DENSE_DOF_LIMIT or count > N // 4:
        values, vecs = eigh(K.toarray(), M.toarray(), subset_by_index=[0, count - 1])
        solver = "dense eigh"
    else:
        shift = -1e-6 * float(K.diagonal().mean() / M.diagonal().mean())
        lu = splu((K - shift * M).tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0)
        inverse = LinearOperator((N, N), matvec=lu.solve, dtype=np.float64)
        values, vecs = eigsh(K, k=count, M=M, sigma=shift, which="LM", OPinv=inverse)
        vecs = vecs / np.sqrt(np.einsum("ij,ij->j", vecs, M @ vecs))
        solver = "sparse shift-invert eigsh (SuperLU, MMD on A^T + A)"
    vectors = vecs.reshape(n, dim, -1)
    return _finish(points, values, vectors, dict(solver=solver, bars=int(len(edges)), dof=N))
