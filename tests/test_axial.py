"""Bar (axial) elements: zero-energy modes, symmetry, definiteness, sparse vs dense solver."""
import numpy as np
import pytest
from scipy.spatial import ConvexHull

from modalmorph import modes as modes_mod
from modalmorph.axial import bar_edges, bar_matrices, delaunay_edges, hinge_edges
from modalmorph.materials import Material
from modalmorph.modes import axial_modes
from modalmorph.shape import Shape

MAT = Material(E=5.0, nu=0.3, rho=2.0)


def _zero_modes(points, edges):
    K, M = bar_matrices(points, edges, MAT)
    w = np.linalg.eigvalsh(np.linalg.solve(np.linalg.cholesky(M.toarray()),
                                           np.linalg.solve(np.linalg.cholesky(M.toarray()), K.toarray()).T))
    return int(np.sum(w < 1e-9 * w.max()))


def test_contour_delaunay_truss_has_exactly_three_zero_modes(contour_pair):
    X = contour_pair.source.points
    assert _zero_modes(X, bar_edges(contour_pair.source)) == 3


def test_ring_of_bars_alone_is_a_mechanism(contour_pair):
    X = contour_pair.source.points
    assert _zero_modes(X, contour_pair.source.edges()) > 3


def test_closed_surface_truss_has_exactly_six_zero_modes(surface_pair):
    S = surface_pair.source
    assert _zero_modes(S.points, S.edges()) == 6


def _open_cup(closed):
    """The closed synthetic surface with its top cut off: a cup with one boundary loop."""
    X = closed.points
    tris = closed.triangles()
    tris = tris[X[tris].mean(axis=1)[:, 2] < 0.3 * X[:, 2].max()]
    keep = np.unique(tris)
    index = -np.ones(len(X), dtype=int)
    index[keep] = np.arange(len(keep))
    return X[keep], index[tris]


def test_open_surface_needs_hinge_bars(surface_pair):
    X, tris = _open_cup(surface_pair.source)
    S = Shape(X, polys=tuple(tris))
    assert _zero_modes(X, S.edges()) > 6
    assert _zero_modes(X, bar_edges(S)) == 6


@pytest.mark.parametrize("mass", ["lumped", "consistent"])
def test_matrices_symmetric_semidefinite_and_mass_conserved(contour_pair, mass):
    X = contour_pair.source.points
    edges = delaunay_edges(X)
    K, M = bar_matrices(X, edges, MAT, mass)
    assert abs(K - K.T).max() < 1e-12 * abs(K).max()
    assert abs(M - M.T).max() == 0
    assert np.linalg.eigvalsh(K.toarray()).min() > -1e-9 * abs(K).max()
    assert np.linalg.eigvalsh(M.toarray()).min() > 0
    total = MAT.rho * np.linalg.norm(X[edges[:, 1]] - X[edges[:, 0]], axis=1).sum()
    ones = np.tile([1.0, 0.0], len(X))
    assert ones @ (M @ ones) == pytest.approx(total)


def test_hinge_edges_join_opposite_vertices():
    tris = np.array([[0, 1, 2], [2, 1, 3]])
    assert hinge_edges(tris).tolist() == [[0, 3]]


def test_sparse_shift_invert_matches_dense(monkeypatch, surface_pair):
    S = surface_pair.source
    edges = bar_edges(S)
    dense = axial_modes(S.points, edges, MAT, count=20)
    monkeypatch.setattr(modes_mod, "DENSE_DOF_LIMIT", 10)
    sparse = axial_modes(S.points, edges, MAT, count=20)
    assert sparse.info["solver"].startswith("sparse")
    np.testing.assert_allclose(sparse.values[6:], dense.values[6:], rtol=1e-8)
    K, M = bar_matrices(S.points, edges, MAT, "consistent")
    phi = sparse.matrix()
    np.testing.assert_allclose(phi.T @ (M @ phi), np.eye(20), atol=1e-8)
    assert sparse.rigid.sum() == 6
