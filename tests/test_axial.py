"""Bar (axial) elements: zero-energy modes, symmetry, definiteness, sparse vs dense solver."""
import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st
import pytest
from scipy.sparse import coo_matrix
from scipy.spatial import Delaunay

from modalmorph.fem import modes as modes_mod
from modalmorph.fem.axial import _simplex_edges, bar_edges, bar_matrices, delaunay_edges, hinge_edges
from modalmorph.materials import Material
from modalmorph.fem.modes import truss_modes
from modalmorph.fem.rigid import rigid_fields
from modalmorph.shape import Shape, unique_edges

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
    K, M = bar_matrices(S.points, edges, MAT, "consistent")
    dense = truss_modes(S.points, K, M, count=20)
    monkeypatch.setattr(modes_mod, "DENSE_DOF_LIMIT", 10)
    sparse = truss_modes(S.points, K, M, count=20)
    assert sparse.info["solver"].startswith("sparse")
    np.testing.assert_allclose(sparse.values[6:], dense.values[6:], rtol=1e-8)
    phi = sparse.matrix()
    np.testing.assert_allclose(phi.T @ (M @ phi), np.eye(20), atol=1e-8)
    assert sparse.rigid.sum() == 6


def _coo_bar_matrices(points, edges, mass):
    """Reference assembly: every bar's blocks as COO entries, summed by ``tocsr``."""
    n, dim = points.shape
    edges = np.asarray(edges, dtype=np.int64)
    vec = points[edges[:, 1]] - points[edges[:, 0]]
    length = np.linalg.norm(vec, axis=1)
    e = vec / length[:, None]
    ke = (MAT.E / length)[:, None, None] * np.einsum("ma,mb->mab", e, e)
    rows, cols, vals = [], [], []
    for p, q, sign in ((0, 0, 1.0), (1, 1, 1.0), (0, 1, -1.0), (1, 0, -1.0)):
        r = edges[:, p][:, None, None] * dim + np.arange(dim)[None, :, None]
        c = edges[:, q][:, None, None] * dim + np.arange(dim)[None, None, :]
        rows.append(np.broadcast_to(r, ke.shape).ravel())
        cols.append(np.broadcast_to(c, ke.shape).ravel())
        vals.append(sign * ke.ravel())
    K = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                   shape=(n * dim, n * dim)).tocsr()
    if mass == "lumped":
        return K, None
    bar_mass = MAT.rho * length
    rows, cols, vals = [], [], []
    for p, q, w in ((0, 0, 2.0), (1, 1, 2.0), (0, 1, 1.0), (1, 0, 1.0)):
        for a in range(dim):
            rows.append(edges[:, p] * dim + a)
            cols.append(edges[:, q] * dim + a)
            vals.append(w * bar_mass / 6.0)
    M = coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                   shape=(n * dim, n * dim)).tocsr()
    return K, M


def _identical_csr(A, B):
    return (A.shape == B.shape and A.indptr.dtype == B.indptr.dtype
            and A.indices.dtype == B.indices.dtype and np.array_equal(A.indptr, B.indptr)
            and np.array_equal(A.indices, B.indices)
            and np.array_equal(A.data.view(np.int64), B.data.view(np.int64)))


@pytest.mark.parametrize("case", ["surface", "contour", "repeated"])
@pytest.mark.parametrize("mass", ["lumped", "consistent"])
def test_row_assembly_equals_coo_assembly_bit_for_bit(contour_pair, surface_pair, case, mass):
    if case == "contour":
        X, edges = contour_pair.source.points, bar_edges(contour_pair.source)
    else:
        X, edges = surface_pair.source.points, bar_edges(surface_pair.source)
    if case == "repeated":                  # repeated and reversed bars, shuffled
        edges = np.concatenate([edges, edges[::5, ::-1], edges[::7]])
        edges = edges[np.random.default_rng(0).permutation(len(edges))]
    K, M = bar_matrices(X, edges, MAT, mass)
    K_ref, M_ref = _coo_bar_matrices(X, edges, mass)
    assert _identical_csr(K, K_ref)
    if M_ref is not None:
        assert _identical_csr(M, M_ref)


def _mixed_polygons():
    """A bumpy grid of quads with every third cell split into two triangles, plus a polyline."""
    g = 12
    i, j = np.meshgrid(np.arange(g), np.arange(g), indexing="ij")
    X = np.column_stack([i.ravel(), j.ravel(), np.sin(i.ravel() / 3.0) * np.cos(j.ravel() / 4.0)])
    polys = []
    for a in range(g - 1):
        for b in range(g - 1):
            q = [a * g + b, (a + 1) * g + b, (a + 1) * g + b + 1, a * g + b + 1]
            polys += [np.array(q)] if (a + b) % 3 else [np.array(q[:3]), np.array([q[0], q[2], q[3]])]
    return Shape(X.astype(float), lines=(np.array([0, 13, 26, 27, 0]),), polys=tuple(polys))


def _row_unique(pairs):
    return np.unique(np.sort(pairs, axis=1), axis=0)


def _lexsort_hinges(tris):
    """Reference hinge bars: edges matched by a lexsort of sorted rows, np.unique on rows."""
    t = np.asarray(tris, dtype=np.int64)
    key = np.sort(np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]]), axis=1)
    apex = np.concatenate([t[:, 2], t[:, 0], t[:, 1]])
    order = np.lexsort((key[:, 1], key[:, 0]))
    key, apex = key[order], apex[order]
    same = np.all(key[1:] == key[:-1], axis=1)
    pairs = np.column_stack([apex[:-1][same], apex[1:][same]])
    return _row_unique(pairs[pairs[:, 0] != pairs[:, 1]])


def _same(a, b):
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)


@pytest.mark.parametrize("which", ["closed", "open", "mixed"])
def test_edges_equal_the_row_unique_reference(surface_pair, which):
    if which == "closed":
        S = surface_pair.source
    elif which == "open":
        X, tris = _open_cup(surface_pair.source)
        S = Shape(X, polys=tuple(tris))
    else:
        S = _mixed_polygons()
    rings = [np.column_stack([p, np.roll(p, -1)]) for p in S.polys]
    rings += [np.column_stack([line[:-1], line[1:]]) for line in S.lines]
    pairs = np.concatenate(rings).astype(np.int64)
    assert _same(S.edges(), _row_unique(pairs[pairs[:, 0] != pairs[:, 1]]))
    assert _same(hinge_edges(S.triangles()), _lexsort_hinges(S.triangles()))
    edges = np.concatenate([S.edges(), _lexsort_hinges(S.triangles())])
    assert _same(bar_edges(S), _row_unique(edges))


@pytest.mark.parametrize("dim", [2, 3])
def test_delaunay_edges_equal_the_row_unique_reference(dim):
    X = np.random.default_rng(dim).normal(size=(400, dim))
    simplices = Delaunay(X).simplices
    pairs = np.concatenate([simplices[:, [a, b]] for a in range(dim + 1) for b in range(a + 1, dim + 1)])
    assert _same(delaunay_edges(X), _row_unique(pairs))
    assert delaunay_edges(X).dtype == simplices.dtype


def test_unique_edges_handles_negative_indices_and_no_pairs():
    pairs = np.random.default_rng(0).integers(-4, 9, size=(300, 2)).astype(np.int32)
    assert _same(unique_edges(pairs), _row_unique(pairs))
    assert _same(unique_edges(pairs[:0]), _row_unique(pairs[:0]))


@pytest.mark.parametrize("which", ["contour", "surface"])
def test_rigid_fields_are_the_truss_null_space_and_its_rigid_modes(which, contour_pair, surface_pair):
    """The bar stiffness annihilates every rigid field (an independent check of
    ``rigid_fields``: bars store energy under any shear or stretch), and the modes classed rigid
    are exactly the zero-eigenvalue ones."""
    S = contour_pair.source if which == "contour" else surface_pair.source
    K, M = bar_matrices(S.points, bar_edges(S), MAT)
    Q = rigid_fields(S.points)
    assert np.abs(K @ Q).max() < 1e-12 * abs(K).max()
    stretch = Q.copy()
    stretch[0::S.dim] *= 2.0                        # an x-stretch of the rotation field is not rigid
    assert np.abs(K @ stretch[:, -1]).max() > 1e-3 * abs(K).max()
    modes = truss_modes(S.points, K, M, count=20)
    n_r = 3 if S.dim == 2 else 6
    assert np.flatnonzero(modes.rigid).tolist() == list(range(n_r))
    assert np.all(modes.values[:n_r] == 0.0) and np.all(modes.values[n_r:] > 0)
    np.testing.assert_allclose(modes.rigid_fraction[:n_r], 1.0, atol=1e-9)


def test_modal_energy_equals_the_nodal_energy(contour_pair):
    """1/2 x^T Lambda x of M-orthonormal truss modes equals 1/2 u^T K u of u = Phi x."""
    from modalmorph.dynamics.energy import modal_energy, stiffness_energy
    S = contour_pair.source
    K, M = bar_matrices(S.points, bar_edges(S), MAT)
    modes = truss_modes(S.points, K, M, count=30)
    x = np.random.default_rng(3).normal(size=(4, 30))
    u = x @ modes.matrix().T
    np.testing.assert_allclose(modal_energy(modes.values, x, MAT.E), stiffness_energy(K, u, MAT.E),
                               rtol=1e-8)


def _turned(points: np.ndarray, degrees: float, shift=(0.0, 0.0), scale: float = 1.0) -> np.ndarray:
    a = np.radians(degrees)
    return scale * points @ np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]).T + np.asarray(shift)


def _edge_set(points: np.ndarray) -> set:
    return set(map(tuple, delaunay_edges(points).tolist()))


def _qhull_edge_set(points: np.ndarray) -> set:
    """The edges of qhull's own triangulation, ties broken as it breaks them."""
    return set(map(tuple, _simplex_edges(Delaunay(points).simplices).tolist()))


def _pixel_contour() -> np.ndarray:
    """A limacon traced on a unit pixel grid, as a segmentation's contour is: runs of collinear
    points and cocircular quadruples everywhere."""
    t = np.linspace(0.0, 2.0 * np.pi, 120, endpoint=False)
    r = 20.0 + 6.0 * np.cos(t)
    P = np.round(np.column_stack([r * np.cos(t), 0.8 * r * np.sin(t)]))
    _, first = np.unique(P, axis=0, return_index=True)
    return P[np.sort(first)]


def test_a_pixel_contour_truss_does_not_depend_on_its_pose():
    """qhull ties collinear and cocircular points by the coordinates' rounding: turned 40 degrees,
    this contour's triangulation differs in several edges; the Delaunay graph does not."""
    P = _pixel_contour()
    base = _edge_set(P)
    assert _qhull_edge_set(_turned(P, 40.0, (37.0, 74.0))) != _qhull_edge_set(P)
    for degrees, shift, scale in ((40.0, (37.0, 74.0), 1.0), (123.0, (0.0, 0.0), 1.0),
                                  (0.0, (0.0, 0.0), 1000.0), (271.0, (-5.5, 2.25), 1e-3)):
        assert _edge_set(_turned(P, degrees, shift, scale)) == base, (degrees, scale)
    assert _zero_modes(P, delaunay_edges(P)) == 3


def test_collinear_hull_points_are_not_bridged_and_cocircular_cells_get_both_diagonals():
    # Three collinear points on the bottom of the hull: no bar from end to end over the middle.
    P = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [1.0, 1.5]])
    assert _edge_set(P) == {(0, 1), (1, 2), (0, 3), (1, 3), (2, 3)}
    # A square's corners are cocircular: both diagonals are Delaunay edges.
    Q = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    assert _edge_set(Q) == {(0, 1), (1, 2), (2, 3), (0, 3), (0, 2), (1, 3)}
    # Points in general position: the triangulation's own edges.
    R = np.random.default_rng(4).random((30, 2))
    assert _edge_set(R) == _qhull_edge_set(R)


@settings(max_examples=60, deadline=None)
@given(cells=st.sets(st.tuples(st.integers(0, 9), st.integers(0, 9)), min_size=5, max_size=40),
       degrees=st.floats(0.0, 360.0), scale=st.sampled_from([1e-3, 0.37, 1.0, 25.0, 1e3]),
       shift=st.tuples(st.floats(-100.0, 100.0), st.floats(-100.0, 100.0)))
def test_grid_points_get_one_delaunay_graph_in_every_pose(cells, degrees, scale, shift):
    P = np.array(sorted(cells), dtype=np.float64)
    centred = P - P.mean(axis=0)
    assume(np.linalg.matrix_rank(centred, tol=1e-9) == 2)          # not all on one line
    assert _edge_set(_turned(P, degrees, shift, scale)) == _edge_set(P)
