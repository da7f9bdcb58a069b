"""Modes: generalized eigenproblem residual, M-orthonormality, order, exact rigid modes."""
import numpy as np
import pytest

from pathlib import Path

from scipy.linalg import eigh, null_space

import modalmorph as mm
from modalmorph.fem.gaussian import nodal_matrices
from modalmorph.fem import modes as fem_modes
from modalmorph.fem.modes import (_complement, _reflect, gaussian_modes, literal_gaussian_modes, lowest_eigh,
                                   zero_rounding)
from modalmorph.fem.rigid import rigid_basis, rigid_fields
from modalmorph.geometry import frame_of, mean_spacing
from modalmorph.materials import Material

MAT = Material(E=2.0, nu=0.35, rho=1.5)


def _sunnybrook_lv():
    pytest.importorskip("vtkmodules")
    from modalmorph.io.vtkio import read_polydata, shape_from_polydata
    path = (Path(mm.__file__).parent / "data" / "sunnybrook" / "SC-HF-I-07" / "2d" / "slice03_ED.vtp")
    return shape_from_polydata(read_polydata(path)).points[::4]


@pytest.mark.parametrize("dim", [2, 3])
def test_gaussian_elastic_modes_solve_the_nodal_problem_without_rigid_part(dim):
    """Independent route: the nodal matrices M = A Ms A, K = A Ks A (formed with G^-1 on a small,
    well-conditioned node set) restricted to the nodal fields Euclidean-orthogonal to the rigid
    ones give the same eigenvalues, and the modes are M-orthonormal with the Lagrange residual of
    the constraint in the rigid fields only."""
    rng = np.random.default_rng(dim)
    X = rng.uniform(size=(12, dim)) * 2.0
    sigma = 0.5
    modes = gaussian_modes(X, sigma, MAT)
    assert modes.info["basis_kept"] == len(X)            # nothing truncated: the full problem
    M, K = nodal_matrices(X, sigma, MAT)                 # component-major dof
    cm = lambda V: V.reshape(len(X), dim, -1).transpose(1, 0, 2).reshape(dim * len(X), -1)
    R = cm(rigid_fields(X))
    P = null_space(R.T)
    expected = eigh(P.T @ K @ P, P.T @ M @ P, eigvals_only=True)
    n_r = R.shape[1]
    np.testing.assert_allclose(modes.values[:n_r], 0.0, atol=0.0)
    np.testing.assert_allclose(modes.values[n_r:], expected, rtol=1e-7)
    phi = cm(modes.vectors[:, :, n_r:])
    np.testing.assert_allclose(phi.T @ M @ phi, np.eye(phi.shape[1]), atol=1e-7)
    np.testing.assert_allclose(R.T @ phi, 0.0, atol=1e-10)
    residual = K @ phi - M @ phi * modes.values[n_r:]
    np.testing.assert_allclose(P.T @ residual, 0.0, atol=1e-6 * np.abs(K).max())
    assert np.all(np.diff(modes.values) >= 0)


def _projector(V):
    q = np.linalg.qr(V)[0]
    return q @ q.T


@pytest.mark.parametrize("case", ["random", "degenerate", "split"])
def test_lowest_eigh_is_eigh_s_lowest_subset(case):
    """lowest_eigh's eigenpairs are eigh's lowest: eigenvalues to rounding, orthonormal vectors,
    the same eigenspaces (a degenerate cluster, also one shared by the two blocks of a matrix that
    splits, which its tridiagonal does at an exactly zero off-diagonal entry)."""
    rng = np.random.default_rng(7)
    n, count = 60, 12
    if case == "random":
        A = rng.standard_normal((n, n))
        A = A + A.T
        spaces = [slice(k, k + 1) for k in range(count)]
    else:
        values = np.concatenate([[1.0, 2.0, 2.0, 2.0, 3.0], np.linspace(4.0, 9.0, n - 5)])
        if case == "degenerate":
            Q = np.linalg.qr(rng.standard_normal((n, n)))[0]
            A = (Q * values) @ Q.T
        else:                          # two blocks, each with the eigenvalue 2: a shared cluster
            half = n // 2
            A = np.zeros((n, n))
            for block, vals in ((slice(0, half), values[0::2]), (slice(half, n), values[1::2])):
                Q = np.linalg.qr(rng.standard_normal((half, half)))[0]
                A[block, block] = (Q * vals) @ Q.T
        spaces = [slice(0, 1), slice(1, 4), slice(4, 5)]
    A = (A + A.T) / 2.0
    w, V = lowest_eigh(A, count)
    w0, V0 = eigh(A, subset_by_index=[0, count - 1])
    np.testing.assert_allclose(w, w0, rtol=1e-12, atol=1e-12 * np.abs(w0).max())
    np.testing.assert_allclose(V.T @ V, np.eye(count), atol=1e-12)
    np.testing.assert_allclose(A @ V, V * w, atol=1e-11 * np.abs(A).max())
    for space in spaces:
        np.testing.assert_allclose(_projector(V[:, space]), _projector(V0[:, space]), atol=1e-10)


def test_lowest_eigh_falls_back_on_eigh_when_inverse_iteration_fails(monkeypatch):
    """A failure LAPACK reports (stein's info > 0: a vector that did not converge) gives eigh's
    result, not the unconverged vectors."""
    rng = np.random.default_rng(3)
    A = rng.standard_normal((30, 30))
    A = A + A.T
    monkeypatch.setattr(fem_modes, "dstein", lambda d, e, w, block, split: (np.zeros((30, w.size)), 1))
    w, V = lowest_eigh(A, 5)
    w0, V0 = eigh(A, subset_by_index=[0, 4])
    assert np.array_equal(w, w0) and np.array_equal(V, V0)


@pytest.mark.parametrize("rows", [6, 5])
def test_householder_complement_is_the_null_space(rows):
    """Q[:, rank:] of the pivoted QR spans scipy's null space of the constraint rows, also when a
    row repeats (rank 5 of 6), and Q^T A Q's trailing block is Nul^T A Nul in that basis."""
    rng = np.random.default_rng(rows)
    C = rng.standard_normal((6, 40))
    C[5] = C[0] * 2.0 if rows == 5 else C[5]
    h, tau, rank = _complement(C)
    assert rank == rows
    Nul = _reflect(h, tau, np.eye(40)[:, rank:], "N")
    expected = null_space(C)
    assert Nul.shape == expected.shape
    np.testing.assert_allclose(Nul.T @ Nul, np.eye(40 - rank), atol=1e-13)
    np.testing.assert_allclose(expected @ (expected.T @ Nul), Nul, atol=1e-13)
    X = rng.standard_normal((40, 40))
    A = X + X.T
    restricted = _reflect(h, tau, _reflect(h, tau, A, "T").T, "T")[rank:, rank:]
    np.testing.assert_allclose(restricted, Nul.T @ A @ Nul, atol=1e-12)


@pytest.mark.parametrize("which", ["contour", "surface", "sunnybrook"])
def test_gaussian_rigid_modes_are_exact(which, contour_pair, surface_pair):
    """The first 3 (2D) or 6 (3D) modes are exactly rigid with eigenvalue exactly 0; every elastic
    mode has positive energy and no rigid share; a rigid nodal motion has no elastic coordinate."""
    P = {"contour": lambda: contour_pair.source.points, "surface": lambda: surface_pair.source.points,
         "sunnybrook": _sunnybrook_lv}[which]()
    X = frame_of(P).apply(P)
    modes = gaussian_modes(X, 3 * mean_spacing(X), MAT)
    n_r = 3 if X.shape[1] == 2 else 6
    assert np.flatnonzero(modes.rigid).tolist() == list(range(n_r))
    assert np.all(modes.values[:n_r] == 0.0) and np.all(modes.values[n_r:] > 0)
    np.testing.assert_allclose(modes.rigid_fraction[:n_r], 1.0, rtol=1e-12)
    assert modes.rigid_fraction[n_r:].max() < 1e-20
    phi = modes.matrix()
    rigid_motion = rigid_basis(X, X.mean(axis=0)) @ np.arange(1.0, n_r + 1)
    x = np.linalg.lstsq(phi, rigid_motion, rcond=None)[0]
    assert np.abs(x[n_r:]).max() < 1e-9 * np.abs(x[:n_r]).max()
    np.testing.assert_allclose(phi @ x, rigid_motion, atol=1e-10 * np.abs(rigid_motion).max())


@pytest.mark.parametrize("element", ["sclaroff", "axial", "literal"])
def test_lowest_modes_only_are_the_full_solve_s_lowest(element, surface_pair):
    """``count`` modes: the lowest of the full solve (eigenvalues, and each non-degenerate mode up
    to sign, at the nodes and in the Gaussian coefficients); the pipeline's target model holds
    the rigid modes and the ones the matching compares."""
    from modalmorph import pipeline
    from modalmorph.fem.axial import bar_edges, bar_matrices
    from modalmorph.fem.modes import truss_modes
    from modalmorph.options import make_options
    S = surface_pair.target
    X = frame_of(S.points).apply(S.points)
    sigma = 3 * mean_spacing(X)
    if element == "axial":
        K, M = bar_matrices(X, bar_edges(mm.Shape(X, S.lines, S.polys)), MAT)
        solve = lambda count: truss_modes(X, K, M, count=count, dense=True)
    else:
        solve = lambda count: (gaussian_modes if element == "sclaroff" else literal_gaussian_modes)(
            X, sigma, MAT, count)
    full, low = solve(None), solve(30)
    assert low.count == 30 and full.count > 200
    np.testing.assert_allclose(low.values, full.values[:30], rtol=1e-9, atol=1e-12 * full.values.max())
    assert np.array_equal(low.rigid, full.rigid[:30])
    gaps = np.diff(full.values[:31]) / full.values[30]
    simple = [k for k in np.flatnonzero(~low.rigid) if gaps[k] > 1e-3 and (k == 0 or gaps[k - 1] > 1e-3)]
    assert len(simple) > 10
    for k in simple:
        a, b = full.vectors[:, :, k].ravel(), low.vectors[:, :, k].ravel()
        np.testing.assert_allclose(b * np.sign(a @ b), a, atol=1e-7 * np.abs(a).max())
        if element != "axial":
            c, d = full.coefficients[:, k], low.coefficients[:, k]
            np.testing.assert_allclose(d * np.sign(c @ d), c, atol=1e-7 * np.abs(c).max())
    if element == "literal":
        return
    models = pipeline._build(surface_pair.source, S, make_options(element=element), None, {})
    assert models.modes2.count == 6 + pipeline.wanted_match_modes(3, element)
    kept = 3 * (models.X1.shape[0] if element == "axial" else models.modes1.info["basis_kept"])
    assert models.modes1.count == kept                   # the source: every mode


def test_modes_without_coefficients_are_the_same_and_the_reduced_path_keeps_them(surface_pair):
    """``coefficients=False`` leaves the modes bit for bit and drops only the Gaussian and rigid
    coefficients; the pipeline asks for them on the reduced path alone, which interpolates them."""
    from modalmorph import pipeline
    from modalmorph.options import make_options
    X = frame_of(surface_pair.source.points).apply(surface_pair.source.points)
    sigma = 3 * mean_spacing(X)
    full, bare = gaussian_modes(X, sigma, MAT), gaussian_modes(X, sigma, MAT, coefficients=False)
    for name in ("values", "vectors", "rigid_fraction", "rigid"):
        assert np.array_equal(getattr(full, name), getattr(bare, name)), name
    assert full.info == bare.info
    assert bare.coefficients is None and bare.rigid_coefficients is None
    assert full.coefficients.shape == (X.size, full.count)
    S, T = surface_pair.source, surface_pair.target
    dense = pipeline._build(S, T, make_options(), None, {})
    assert dense.modes1.coefficients is None and dense.nodes1 is None
    reduced = pipeline._build(S, T, make_options(scale="reduced", nodes=60), None, {})
    assert reduced.nodes1 is not None and reduced.modes1.coefficients.shape == (3 * 60, reduced.modes1.count)


@pytest.mark.parametrize("which", ["contour", "sunnybrook"])
def test_literal_gaussian_element_has_no_rigid_mode(which, contour_pair):
    """Why the engine adds the rigid part: the element as published has no zero-energy mode
    (its lowest eigenvalues are 0.3-0.7 of the first mode classed elastic) and on a contour a
    translation is spread over several modes, one of which is classed elastic."""
    P = contour_pair.source.points if which == "contour" else _sunnybrook_lv()
    X = frame_of(P).apply(P)
    modes = literal_gaussian_modes(X, 3 * mean_spacing(X), MAT)
    assert modes.info["zero_energy_modes"] == 0
    w1 = modes.values[modes.elastic[0]]
    assert 0.2 < modes.values[0] / w1 < 0.8
    R = rigid_basis(X, X.mean(axis=0))
    R /= np.linalg.norm(R, axis=0)
    F = modes.matrix()[:, :10]
    share = (R.T @ (F / np.linalg.norm(F, axis=0))) ** 2     # (rigid field, mode)
    assert share[:2].max() < 0.95                            # no mode is a pure translation
    assert share[:2][:, modes.elastic[:5]].max() > 0.05      # and an "elastic" one carries some


def test_negative_eigenvalues_are_refused_and_rounding_is_zeroed():
    assert zero_rounding(np.array([-1e-12, 2e-11, 1.0, 5.0])).tolist() == [0.0, 0.0, 1.0, 5.0]
    with pytest.raises(mm.ModalMorphError, match="negative-energy mode"):
        zero_rounding(np.array([-1e-6, 1.0]))


def test_ill_conditioned_sigma_is_handled_without_inverse(contour_pair):
    X = contour_pair.source.points / 40.0
    spacing = np.median(np.linalg.norm(np.diff(X, axis=0), axis=1))
    modes = gaussian_modes(X, 4.0 * spacing, MAT)
    assert np.all(np.isfinite(modes.values)) and np.all(np.isfinite(modes.vectors))
    assert modes.info["basis_kept"] < modes.info["basis_size"]
    assert modes.values.min() > -1e-8 * modes.values.max()
