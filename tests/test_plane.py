"""Contours on an oblique plane in 3D coordinates (modalmorph.plane): matched and morphed in their
plane, every result carried back into world coordinates, as the same pair given in 2D."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.spatial.transform import Rotation

import modalmorph as mm
from modalmorph.geometry import bbox_diagonal
from modalmorph.plane import common_plane
from modalmorph.shape import Shape
from test_transitions import dimpled_pair


def _lifted(shape, turn, shift):
    """A 2D shape placed in 3D: z = 0, turned by ``turn`` (3, 3), moved by ``shift``."""
    return Shape(np.column_stack([shape.points, np.zeros(shape.n)]) @ turn.T + shift, shape.lines,
                 shape.polys)


def _embedding(shape, lifted, plane):
    """The affine map (3, 2) from the 2D shape's coordinates to its lifted copy's plane
    coordinates (a rotation or a reflection, and a shift), fitted on the points."""
    X = np.column_stack([shape.points, np.ones(shape.n)])
    return np.linalg.lstsq(X, plane.to_plane(lifted.points), rcond=None)[0]


@settings(max_examples=6, deadline=None)
@given(angles=st.tuples(st.floats(-180, 180), st.floats(5, 85) | st.floats(-85, -5), st.floats(-180, 180)),
       far=st.sampled_from([0.0, 1e3]), element=st.sampled_from(["sclaroff", "axial"]))
def test_a_contour_pair_on_an_oblique_plane_morphs_as_in_2d(angles, far, element):
    """Issue 10's dimpled pair on a plane tilted 5 to 85 degrees (a z = const plane is the 2D
    path itself), near the origin or 1e3 from it: the
    same matches and the same frames (carried onto the plane) as the 2D pair, every frame on the
    plane, the similarity a proper 3D rotation about the plane's normal."""
    S, T = dimpled_pair()
    turn = Rotation.from_euler("zyx", angles, degrees=True).as_matrix()
    shift = np.array([5.0, -7.0, 3.0]) + far
    S3, T3 = _lifted(S, turn, shift), _lifted(T, turn, shift)
    flat = mm.morph(S, T, element=element)
    oblique = mm.morph(S3, T3, element=element)
    plane = common_plane(S3, T3, None)
    assert oblique.match.info["plane"]["axes"] == plane.axes.tolist()
    assert np.array_equal(oblique.match.target_index, flat.match.target_index)
    A = _embedding(S, S3, plane)
    frames = np.asarray(flat.frames)
    carried = plane.to_world(np.concatenate([frames, np.ones(frames.shape[:2] + (1,))], axis=2) @ A)
    size = bbox_diagonal(T.points)
    assert np.abs(np.asarray(oblique.frames) - carried).max() < 1e-7 * size
    off = np.abs((np.asarray(oblique.frames) - plane.origin) @ plane.normal)
    assert off.max() < 1e-9 * size
    R = oblique.match.rotation
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R @ plane.normal, plane.normal, atol=1e-12)
    # The world similarity takes the source's matched points where the plane's one does.
    y = oblique.match.scale * S3.points @ R.T + oblique.match.translation
    flat_y = flat.match.scale * S.points @ np.asarray(flat.match.rotation).T + flat.match.translation
    np.testing.assert_allclose(y, plane.to_world(np.column_stack([flat_y, np.ones(S.n)]) @ A),
                               atol=1e-7 * size)
    # The distances too (the metrics are over the target's bounding-box diagonal in its plane).
    np.testing.assert_allclose(oblique.metrics["hausdorff"] * bbox_diagonal(plane.to_plane(T3.points)),
                               flat.metrics["hausdorff"] * size, atol=1e-9 * size)


def test_contours_on_two_planes_are_refused_with_the_fixes():
    """Source and target on planes 20 degrees apart: no common plane, so the planar source is
    refused, the message naming both fixes."""
    S, T = dimpled_pair()
    S3 = _lifted(S, np.eye(3), np.zeros(3))
    S3 = Shape(S3.points + [0.0, 0.0, 1.0] * S3.points[:, :1] * 0.1, S3.lines)  # tilted, planar
    T3 = _lifted(T, Rotation.from_euler("x", 20, degrees=True).as_matrix(), np.zeros(3))
    with pytest.raises(mm.ModalMorphError, match="one plane.*give both in one plane.*dim=2"):
        mm.morph(S3, T3)


def test_dim_2_takes_an_oblique_pair_into_its_plane_not_onto_x_y():
    """``dim=2`` with an oblique pair: the frames are on the pair's plane in world coordinates (a
    projection onto x, y would foreshorten it), the same as without ``dim``; a z = const pair is
    still given in x, y."""
    S, T = dimpled_pair()
    turn = Rotation.from_euler("y", 50, degrees=True).as_matrix()
    S3, T3 = _lifted(S, turn, np.zeros(3)), _lifted(T, turn, np.zeros(3))
    forced, free = mm.morph(S3, T3, dim=2), mm.morph(S3, T3)
    assert np.asarray(forced.frames).shape[2] == 3
    np.testing.assert_array_equal(forced.frames, free.frames)
    flat = mm.morph(_lifted(S, np.eye(3), [0, 0, 4.0]), _lifted(T, np.eye(3), [0, 0, 4.0]), dim=2)
    assert np.asarray(flat.frames).shape[2] == 2 and "plane" not in flat.match.info


def test_a_keyframe_sequence_on_an_oblique_plane_is_the_2d_sequence_carried_onto_it():
    """ED -> ES -> a third phase -> ED given on an oblique plane: every frame on the plane, the
    frames those of the same sequence given in 2D, carried onto the plane."""
    S, T = dimpled_pair()
    third = Shape(0.95 * S.points + [2.0, -1.0], S.lines)
    turn = Rotation.from_euler("xyz", [30, 20, 10], degrees=True).as_matrix()
    shift = np.array([5.0, 6.0, 7.0])
    flat = mm.sequence([S, T, third], periodic=True)
    lifted = [_lifted(k, turn, shift) for k in (S, T, third)]
    oblique = mm.sequence(lifted, periodic=True)
    frames = np.asarray(flat.frames)
    carried = np.concatenate([frames, np.zeros(frames.shape[:2] + (1,))], axis=2) @ turn.T + shift
    size = bbox_diagonal(T.points)
    assert np.abs(np.asarray(oblique.frames) - carried).max() < 1e-7 * size
    np.testing.assert_array_equal(oblique.keyframe_times, flat.keyframe_times)
    assert max(oblique.metrics["keyframe_mean_distance"]) <= 0.01
