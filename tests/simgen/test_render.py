"""Ray casting and tracking against known objects and known twists."""
import numpy as np
import pytest
import trimesh

from motionfield.geometry import K_from_fov, crop_resize_K, make_T, project, transform_points, twist_exp, unproject
from motionfield.simgen.camera import Pose
from motionfield.simgen.motion import screw_twist
from motionfield.simgen.render import Raycaster, render_frame0, track

H = W = 48
K = K_from_fov(45.0, W, H)
CENTRE = np.array([0.0, 0.0, 0.5])


def _sphere(r=0.05):
    m = trimesh.creation.icosphere(subdivisions=4, radius=r)
    return Raycaster(m.vertices, m.faces), Pose(make_T(np.eye(3), CENTRE))


def _box(extents=(0.12, 0.12, 0.04)):
    m = trimesh.creation.box(extents=extents)
    return Raycaster(m.vertices, m.faces), Pose(make_T(np.eye(3), CENTRE))


def test_frame0_depth_is_the_sphere_surface():
    caster, pose = _sphere()
    f0 = render_frame0(caster, pose, K, H, W)
    assert f0.mask.sum() > 100 and not f0.mask[0, 0]
    pts = unproject(f0.uv, f0.depth[f0.mask], K)
    # on the (tessellated) sphere: within 0.5 mm of radius 5 cm
    assert np.abs(np.linalg.norm(pts - CENTRE, axis=1) - 0.05).max() < 5e-4
    np.testing.assert_allclose(pts, f0.points, atol=1e-6)
    assert (f0.depth[~f0.mask] == 0).all()


def test_motion_and_flow_equal_the_twist_applied_to_unprojected_points():
    caster, pose = _sphere()
    f0 = render_frame0(caster, pose, K, H, W)
    xi = np.array([[0.004, -0.002, 0.003, 0.05, -0.1, 0.02]])
    T = twist_exp(xi)
    tr = track(caster, pose, T, f0, K, H, W, 1e-3)
    X = unproject(f0.uv, f0.depth[f0.mask].astype(np.float64), K)
    Y = transform_points(T[0], X)
    # float32 depth -> ~1e-7 m; the motion itself is computed from the float64 hit points
    np.testing.assert_allclose(tr.moved[0] - f0.points, Y - X, atol=1e-6)
    np.testing.assert_allclose(tr.flow[0], project(Y, K) - f0.uv, atol=1e-3)


def test_plus_x_motion_moves_right_plus_y_moves_down():
    caster, pose = _box()
    f0 = render_frame0(caster, pose, K, H, W)
    for axis, (ku, kv) in ((0, (1, 0)), (1, (0, 1))):
        v = np.zeros(6)
        v[axis] = 0.01
        tr = track(caster, pose, twist_exp(v[None]), f0, K, H, W, 1e-3)
        du, dv = tr.flow[0, :, 0], tr.flow[0, :, 1]
        expect = 0.01 * K[0, 0] / 0.48  # front face at z = 0.48 m
        if ku:
            np.testing.assert_allclose(du, expect, rtol=1e-6)
            np.testing.assert_allclose(dv, 0.0, atol=1e-9)
        else:
            np.testing.assert_allclose(dv, expect, rtol=1e-6)
            np.testing.assert_allclose(du, 0.0, atol=1e-9)


def test_depth1_of_a_face_moving_away_and_visibility():
    caster, pose = _box()
    f0 = render_frame0(caster, pose, K, H, W)
    T = twist_exp(np.array([[0.0, 0.0, 0.01, 0.0, 0.0, 0.0]]))
    tr = track(caster, pose, T, f0, K, H, W, 1e-3)
    assert tr.visible.all()
    # fronto-parallel face: frame 1 shows depth 0.49 wherever the tracked pixel still sees the face
    seen = tr.depth1[0] > 0
    assert seen.mean() > 0.9
    np.testing.assert_allclose(tr.depth1[0][seen], 0.49, atol=1e-5)
    np.testing.assert_allclose(tr.moved[0][:, 2], 0.49, atol=1e-6)


def test_points_rotating_to_the_back_are_not_visible():
    caster, pose = _sphere()
    f0 = render_frame0(caster, pose, K, H, W)
    half_turn = twist_exp(screw_twist(np.array([0.0, 1.0, 0.0]), CENTRE, np.pi, 0.0)[None])
    tr = track(caster, pose, half_turn, f0, K, H, W, 1e-3)
    rel = f0.points - CENTRE
    front = rel[:, 2] < -0.02  # clearly facing the camera in frame 0 -> clearly at the back in frame 1
    assert front.sum() > 50
    assert not tr.visible[0][front].any()
    # tiny motion: everything stays visible
    still = twist_exp(np.array([[1e-4, 0, 0, 0, 0, 0]]))
    assert track(caster, pose, still, f0, K, H, W, 1e-3).visible.all()


def test_leaving_the_image_is_not_visible_and_has_no_depth1():
    caster, pose = _box()
    f0 = render_frame0(caster, pose, K, H, W)
    T = twist_exp(np.array([[0.3, 0.0, 0.0, 0.0, 0.0, 0.0]]))  # 30 cm to the right: out of view
    tr = track(caster, pose, T, f0, K, H, W, 1e-3)
    assert not tr.visible.any()
    assert (tr.depth1 == 0).all()


def test_screw_twist_fixes_its_axis_and_translates_along_it():
    axis, point = np.array([0.0, 0.0, 1.0]), np.array([0.1, -0.2, 0.5])
    T = twist_exp(screw_twist(axis, point, 0.7, 0.02))
    np.testing.assert_allclose(transform_points(T, point), point + 0.02 * axis, atol=1e-12)
    np.testing.assert_allclose(transform_points(T, point + 0.3 * axis), point + 0.32 * axis, atol=1e-12)


def test_crop_render_equals_full_render_sliced():
    """Ray casting a box at scale 1 with crop_resize_K equals slicing the full-frame render."""
    caster, pose = _box()
    Kf = K_from_fov(45.0, 96, 80)
    full = render_frame0(caster, pose, Kf, 80, 96)
    box = (30, 20, 30 + W, 20 + H)
    crop = render_frame0(caster, pose, crop_resize_K(Kf, box, (H, W)), H, W)
    np.testing.assert_array_equal(crop.mask, full.mask[20:20 + H, 30:30 + W])
    np.testing.assert_allclose(crop.depth, full.depth[20:20 + H, 30:30 + W], atol=1e-6)


@pytest.mark.parametrize("scale", [1.0, 0.1])
def test_pose_scale_matches_scaled_vertices(scale):
    m = trimesh.creation.icosphere(subdivisions=3, radius=0.05 / scale)
    a = render_frame0(Raycaster(m.vertices, m.faces), Pose(make_T(np.eye(3), CENTRE), scale), K, H, W)
    b = render_frame0(Raycaster(m.vertices * scale, m.faces), Pose(make_T(np.eye(3), CENTRE)), K, H, W)
    np.testing.assert_array_equal(a.mask, b.mask)
    np.testing.assert_allclose(a.depth, b.depth, atol=1e-6)
