"""Sclaroff element: closed forms against numerical quadrature entry by entry, nodal matrices."""
import numpy as np
import pytest

from modalmorph.fem.gaussian import basis_mass, basis_stiffness, gaussian_matrix, nodal_matrices
from modalmorph.materials import Material

MAT = Material(E=3.0, nu=0.3, rho=2.0)


def _grid(points, sigma, n_per_axis):
    lo = points.min(axis=0) - 7 * sigma
    hi = points.max(axis=0) + 7 * sigma
    axes = [np.linspace(l, h, n_per_axis) for l, h in zip(lo, hi)]
    cell = np.prod([a[1] - a[0] for a in axes])
    X = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, points.shape[1])
    return X, cell


def _energy_by_quadrature(points, sigma, coeffs, material, n_per_axis):
    """Integral of eps^T D eps over space for u = sum_k c_k g_k (trapezoid on a wide grid)."""
    dim = points.shape[1]
    X, cell = _grid(points, sigma, n_per_axis)
    diff = X[:, None, :] - points[None, :, :]
    g = np.exp(-np.sum(diff ** 2, axis=-1) / (2 * sigma ** 2))
    grad = -diff / sigma ** 2 * g[:, :, None]           # d g_k / d x_b
    du = np.einsum("ak,qkb->qab", coeffs.reshape(dim, -1), grad)  # du_a / dx_b
    lam_like = material.beta * material.alpha
    normal = np.einsum("qaa->qa", du)
    energy = material.beta * np.sum(normal ** 2, axis=1)
    for a in range(dim):
        for b in range(dim):
            if a != b:
                energy += lam_like * normal[:, a] * normal[:, b]
    for a in range(dim):
        for b in range(a + 1, dim):
            energy += material.beta * material.xi * (du[:, a, b] + du[:, b, a]) ** 2
    mass = material.rho * np.sum(np.einsum("ak,qk->qa", coeffs.reshape(dim, -1), g) ** 2, axis=1)
    return energy.sum() * cell, mass.sum() * cell


def _matrices_by_quadrature(points, sigma, material, n_per_axis, chunk=20000):
    """Every entry of the basis stiffness and mass by trapezoidal quadrature on a wide grid.

    Independent of the closed forms' constants: the energy density is written with Lame's
    constants, lambda (tr eps)^2 + 2 mu eps:eps (plane strain in 2D), not with alpha, beta, xi.
    Basis function (a, k) is e_a g_k; rows and columns component-major as in ``basis_stiffness``.
    """
    m, dim = points.shape
    E, nu = material.E, material.nu
    lame, mu = E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))
    X, cell = _grid(points, sigma, n_per_axis)
    K = np.zeros((dim * m, dim * m))
    M = np.zeros((m, m))
    for start in range(0, len(X), chunk):
        diff = X[start:start + chunk, None, :] - points[None, :, :]
        g = np.exp(-np.sum(diff ** 2, axis=-1) / (2 * sigma ** 2))          # (q, m)
        grad = -diff / sigma ** 2 * g[:, :, None]                          # (q, m, dim)
        # strain of e_a g_k: eps_bc = (delta_ab d_c g_k + delta_ac d_b g_k) / 2
        eye = np.eye(dim)
        eps = 0.5 * (np.einsum("ab,qkc->qakbc", eye, grad) + np.einsum("ac,qkb->qakbc", eye, grad))
        eps = eps.reshape(len(g), dim * m, dim, dim)
        trace = np.einsum("qibb->qi", eps)
        K += cell * (lame * trace.T @ trace + 2 * mu * np.einsum("qibc,qjbc->ij", eps, eps))
        M += cell * material.rho * g.T @ g
    return K, M


@pytest.mark.parametrize("dim, n_per_axis", [(2, 301), (3, 61)])
def test_closed_forms_match_quadrature_entry_by_entry(dim, n_per_axis):
    """Every entry of Ks and Ms (not one quadratic form): a wrong constant, sign or exponent in
    any block, or a transposed off-diagonal block, shows."""
    rng = np.random.default_rng(dim)
    pts = rng.normal(size=(5 if dim == 2 else 4, dim))
    sigma = 0.8
    K_quad, M_quad = _matrices_by_quadrature(pts, sigma, MAT, n_per_axis)
    Ks = basis_stiffness(pts, sigma, MAT)
    Ms = basis_mass(pts, sigma, MAT)
    np.testing.assert_allclose(Ks, K_quad, rtol=1e-6, atol=1e-8 * np.abs(K_quad).max())
    np.testing.assert_allclose(Ms, M_quad, rtol=1e-6, atol=1e-8 * np.abs(M_quad).max())


def test_a_misprinted_3d_constant_would_fail_quadrature():
    """The paper's (1 + xi)/2 in 3D differs from the integral: the check above can tell them apart."""
    rng = np.random.default_rng(7)
    pts = rng.normal(size=(4, 3))
    sigma, c = 0.8, rng.normal(size=12)
    e_quad, _ = _energy_by_quadrature(pts, sigma, c, MAT, 71)
    Ks = basis_stiffness(pts, sigma, MAT)
    m = pts.shape[0]
    diff = pts[:, None, :] - pts[None, :, :]
    root_g = np.exp(-np.sum(diff ** 2, axis=-1) / (4 * sigma ** 2))
    wrong = Ks.copy()
    delta = np.pi ** 1.5 * sigma * MAT.beta * ((1 + MAT.xi) / 2 - (0.5 + MAT.xi)) * root_g
    for a in range(3):
        wrong[a * m:(a + 1) * m, a * m:(a + 1) * m] += delta
    assert abs(c @ wrong @ c - e_quad) > 1e-3 * abs(e_quad)


@pytest.mark.parametrize("dim", [2, 3])
def test_nodal_matrices_are_the_basis_matrices_in_nodal_values(dim):
    """M = A Ms A and K = A Ks A with A = G^-1: for nodal values U = G c of any field the nodal
    quadratic forms equal the basis ones (a transposed or missing solve with G fails this)."""
    rng = np.random.default_rng(10 + dim)
    pts = rng.uniform(size=(8, dim)) * 3
    sigma = 0.6
    M, K = nodal_matrices(pts, sigma, MAT)
    G = gaussian_matrix(pts, sigma)
    Ms = np.kron(np.eye(dim), basis_mass(pts, sigma, MAT))
    Ks = basis_stiffness(pts, sigma, MAT)
    for _ in range(3):
        c = rng.normal(size=dim * len(pts))
        d = rng.normal(size=dim * len(pts))
        U, V = np.kron(np.eye(dim), G) @ c, np.kron(np.eye(dim), G) @ d
        assert U @ M @ V == pytest.approx(c @ Ms @ d, rel=1e-8, abs=1e-10 * abs(c @ Ms @ c))
        assert U @ K @ V == pytest.approx(c @ Ks @ d, rel=1e-8, abs=1e-10 * abs(c @ Ks @ c))
    assert np.linalg.eigvalsh(M).min() > 0


def test_gaussian_matrix_is_one_on_diagonal_and_decays():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]])
    G = gaussian_matrix(pts, 1.0)
    assert np.allclose(np.diag(G), 1.0)
    assert G[0, 1] == pytest.approx(np.exp(-0.5))
    assert G[0, 2] == pytest.approx(np.exp(-4.5))
