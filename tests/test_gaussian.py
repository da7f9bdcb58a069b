"""Sclaroff element: closed forms against numerical quadrature, symmetry, definiteness."""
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


@pytest.mark.parametrize("dim, n_per_axis", [(2, 301), (3, 71)])
def test_closed_forms_match_quadrature(dim, n_per_axis):
    rng = np.random.default_rng(dim)
    pts = rng.normal(size=(5 if dim == 2 else 4, dim))
    sigma = 0.8
    c = rng.normal(size=dim * pts.shape[0])
    e_quad, m_quad = _energy_by_quadrature(pts, sigma, c, MAT, n_per_axis)
    Ks = basis_stiffness(pts, sigma, MAT)
    Ms = np.kron(np.eye(dim), basis_mass(pts, sigma, MAT))
    assert c @ Ks @ c == pytest.approx(e_quad, rel=1e-6)
    assert c @ Ms @ c == pytest.approx(m_quad, rel=1e-6)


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
def test_nodal_matrices_symmetric_and_definite(dim):
    rng = np.random.default_rng(10 + dim)
    pts = rng.uniform(size=(8, dim)) * 3
    M, K = nodal_matrices(pts, 0.6, MAT)
    assert np.allclose(M, M.T) and np.allclose(K, K.T)
    assert np.linalg.eigvalsh(M).min() > 0
    assert np.linalg.eigvalsh(K).min() > -1e-9 * np.abs(K).max()


def test_gaussian_matrix_is_one_on_diagonal_and_decays():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [3.0, 0.0]])
    G = gaussian_matrix(pts, 1.0)
    assert np.allclose(np.diag(G), 1.0)
    assert G[0, 1] == pytest.approx(np.exp(-0.5))
    assert G[0, 2] == pytest.approx(np.exp(-4.5))
