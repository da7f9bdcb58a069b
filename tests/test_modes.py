"""Modes: generalized eigenproblem residual, M-orthonormality, order, rigid-mode detection."""
import numpy as np
import pytest

from modalmorph.fem.gaussian import nodal_matrices
from modalmorph.geometry import frame_of, mean_spacing
from modalmorph.materials import Material
from modalmorph.fem.modes import gaussian_modes

MAT = Material(E=2.0, nu=0.35, rho=1.5)


@pytest.mark.parametrize("dim", [2, 3])
def test_gaussian_modes_solve_the_nodal_problem(dim):
    rng = np.random.default_rng(dim)
    X = rng.uniform(size=(12, dim)) * 2.0
    sigma = 0.5
    modes = gaussian_modes(X, sigma, MAT)
    M, K = nodal_matrices(X, sigma, MAT)
    # nodal_matrices uses component-major dof; modes are (n, dim, r)
    phi = modes.vectors.transpose(1, 0, 2).reshape(dim * len(X), -1)
    np.testing.assert_allclose(phi.T @ M @ phi, np.eye(phi.shape[1]), atol=1e-7)
    np.testing.assert_allclose(K @ phi, M @ phi * modes.values, atol=1e-6 * np.abs(K).max())
    assert np.all(np.diff(modes.values) >= 0)


@pytest.mark.parametrize("which, rigid", [("contour", 3), ("surface", 6)])
def test_gaussian_low_modes_are_near_rigid_but_not_zero(which, rigid, contour_pair, surface_pair):
    """Rigid motions come out as low, positive-energy, near-rigid modes (the 2D in-plane rotation
    mixes with deformation: its rigid share is only about 0.4)."""
    shape = (contour_pair if which == "contour" else surface_pair).source
    f = frame_of(shape.points)
    X = f.apply(shape.points)
    modes = gaussian_modes(X, 3 * mean_spacing(X), MAT)
    assert modes.rigid.sum() == rigid
    assert np.all(modes.values > 0)
    shares = np.sort(modes.rigid_fraction[modes.rigid])
    assert np.all(shares[-(rigid - 1):] > 0.8) and shares[0] > 0.3
    assert np.all(modes.rigid_fraction[modes.elastic[:20]] < 0.5)


def test_ill_conditioned_sigma_is_handled_without_inverse(contour_pair):
    X = contour_pair.source.points / 40.0
    spacing = np.median(np.linalg.norm(np.diff(X, axis=0), axis=1))
    modes = gaussian_modes(X, 4.0 * spacing, MAT)
    assert np.all(np.isfinite(modes.values)) and np.all(np.isfinite(modes.vectors))
    assert modes.info["basis_kept"] < modes.info["basis_size"]
    assert modes.values.min() > -1e-8 * modes.values.max()
