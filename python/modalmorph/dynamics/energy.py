"""Strain energy of the transitional shapes' deformation.

The energy is the elastic energy 1/2 u^T K u of the deformation u alone: the rigid part is taken
out first (:mod:`modalmorph.dynamics.rigid`), so any translation or rotation stores none, and a
change of size or shape stores a positive amount.  It is reported divided by Young's modulus E
for the model built on the normalised shape (lengths in units of the source's RMS radius L):
energy / (E L^dim) (per unit thickness in 2D), dimensionless.  E cancels; rho never enters
(K does not depend on it), so doubling rho changes no output; and the same shape in millimetres
and in metres gives the same number.
"""
from __future__ import annotations

import numpy as np


def modal_energy(values: np.ndarray, x: np.ndarray, young: float) -> np.ndarray:
    """1/2 sum_j lambda_j x_j^2 / E for M-orthonormal modes (Phi^T K Phi = Lambda).

    Parameters
    ----------
    values : (r,) array
        Eigenvalues omega^2 of the normalised model, s^-2 (negative rounding counts as 0).
    x : (F, r) array
        Modal coordinates of every frame (sqrt(kg) x normalised length).
    young : float
        Young's modulus E, Pa.

    Returns
    -------
    (F,) array
        Strain energy over E L^dim, dimensionless.
    """
    return 0.5 * (x * x) @ np.maximum(values, 0.0) / young


def stiffness_energy(K, u: np.ndarray, young: float) -> np.ndarray:
    """1/2 u^T K u / E of nodal displacements u (F, n dim, normalised length), with K the sparse
    or dense stiffness of the normalised model (proportional to E); dimensionless."""
    Ku = (K @ u.T).T
    return 0.5 * np.sum(u * Ku, axis=1) / young
