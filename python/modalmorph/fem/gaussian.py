"""Sclaroff's isoparametric Gaussian element: mass and stiffness in closed form.

The displacement field is u(X) = sum_k c_k g_k(X) with Gaussian basis functions
g_k(X) = exp(-|X - X_k|^2 / (2 sigma^2)); nodal values are U = G c.  The element's nodal matrices
are M = A Ms A and K = A Ks A with A = G^-1, where Ms and Ks are the mass and stiffness in the
Gaussian basis (closed forms from the Gaussian integrals, see ``docs/method.md``).  The engine never
forms A: it solves Ks Psi = Ms Psi Omega in the Gaussian basis and maps back with Phi = G Psi.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.distance import pdist, squareform

from ..materials import Material


def gaussian_matrix(points: np.ndarray, sigma: float) -> np.ndarray:
    """G_kl = exp(-|X_k - X_l|^2 / (2 sigma^2)), (m, m), for nodes (m, dim) and width sigma."""
    d2 = squareform(pdist(points, "sqeuclidean"))
    return np.exp(-d2 / (2.0 * sigma * sigma))


def basis_mass(points: np.ndarray, sigma: float, material: Material) -> np.ndarray:
    """Mass of one displacement component in the Gaussian basis, (m, m), kg (for unit lengths).

    Ms_kl = rho (pi sigma^2)^(n/2) sqrt(g_kl), the integral of g_k g_l over R^n times rho.
    """
    n = points.shape[1]
    d2 = squareform(pdist(points, "sqeuclidean"))
    return material.rho * (np.pi * sigma * sigma) ** (n / 2.0) * np.exp(-d2 / (4.0 * sigma * sigma))


def basis_stiffness(points: np.ndarray, sigma: float, material: Material) -> np.ndarray:
    """Stiffness in the Gaussian basis, (n m, n m), component-major blocks [a, b], Pa x length^(n-2).

    Block (a, b) is beta * sum of I_ab terms with the elasticity of an isotropic solid (plane strain
    in 2D):  I_aa = pi^(n/2) sigma^(n-2) [1/2 - d_a^2 / (4 sigma^2)] sqrt(g) and, for a != b,
    I_ab = -pi^(n/2) sigma^(n-2) d_a d_b / (4 sigma^2) sqrt(g), with d = X_k - X_l.
    Diagonal block a: beta (I_aa + xi sum_{b != a} I_bb); off-diagonal: beta (alpha + xi) I_ab.
    """
    m, n = points.shape
    diff = points.T[:, :, None] - points.T[:, None, :]        # (n, m, m): diff[a] = (d_a)_kl
    s2 = sigma * sigma
    root_g = np.exp(-np.einsum("akl,akl->kl", diff, diff) / (4.0 * s2))
    scale = np.pi ** (n / 2.0) * sigma ** (n - 2)
    same = [scale * (0.5 - diff[a] ** 2 / (4.0 * s2)) * root_g for a in range(n)]
    beta, alpha, xi = material.beta, material.alpha, material.xi
    K = np.empty((n * m, n * m))
    for a in range(n):
        block = same[a] + xi * sum(same[c] for c in range(n) if c != a)
        K[a * m:(a + 1) * m, a * m:(a + 1) * m] = beta * block
        for b in range(a + 1, n):
            # Block (b, a) is the same matrix: d_a d_b is symmetric in a and b.
            block = -beta * (alpha + xi) * scale * diff[a] * diff[b] / (4.0 * s2) * root_g
            K[a * m:(a + 1) * m, b * m:(b + 1) * m] = block
            K[b * m:(b + 1) * m, a * m:(a + 1) * m] = block
    return K


def nodal_matrices(points: np.ndarray, sigma: float, material: Material) -> tuple[np.ndarray, np.ndarray]:
    """The element's nodal mass and stiffness M = A Ms A, K = A Ks A (component-major dof).

    For tests and small, well-conditioned node sets only (it solves with G); the engine itself
    never needs them.
    """
    m, n = points.shape
    G = gaussian_matrix(points, sigma)
    Ms = basis_mass(points, sigma, material)
    A_blocks = np.kron(np.eye(n), G)
    M1 = np.linalg.solve(G, np.linalg.solve(G, Ms).T)
    K = np.linalg.solve(A_blocks, np.linalg.solve(A_blocks, basis_stiffness(points, sigma, material)).T)
    return np.kron(np.eye(n), (M1 + M1.T) / 2.0), (K + K.T) / 2.0
