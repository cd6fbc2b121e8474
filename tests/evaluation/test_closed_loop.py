"""The control loop's pieces: field -> rigid motion -> gripper target (frame algebra), path deviation, holds."""
import numpy as np
import pytest

from motionfield.evaluation.closed_loop import (SEGMENTERS, ClosedLoop, NoActionError, SimMaskSegmenter,
                                                field_point_pairs, fit_object_motion, gripper_target,
                                                path_deviation, scale_motion)
from motionfield.evaluation.config import POLICY_SOURCES, SEGMENTER_NAMES, ControlConfig
from motionfield.evaluation.pipeline import POLICY_SOURCES as POLICY_SOURCE_BUILDERS
from motionfield.geometry import (depth_to_points, invert, make_K, make_T, random_se3, so3_exp,
                                  transform_points)
from motionfield.policy.policy import PolicyInputError


def _box_depth(H=60, W=80, z=0.45):
    """A tilted plane with a bump: depth (H,W) m and a mask of an object region."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    depth = z + 0.0008 * (u - W / 2) + 0.0004 * (v - H / 2) + 0.02 * np.exp(-((u - 40) ** 2 + (v - 30) ** 2) / 80)
    mask = (abs(u - 40) < 18) & (abs(v - 30) < 14)
    return depth.astype(np.float32), mask


def _field_of_motion(depth, mask, K, T_o):
    P0 = depth_to_points(depth, K)
    P1 = transform_points(T_o, P0)
    field = np.zeros((4, *depth.shape), np.float32)
    field[0][mask] = depth[mask]
    field[1:, mask] = (P1 - P0)[mask].T
    return field


def _rand_pose(rng, trans=0.5):
    return make_T(so3_exp(rng.normal(size=3)), rng.uniform(-trans, trans, 3))


def test_registries_match_config_names():
    assert sorted(POLICY_SOURCE_BUILDERS) == sorted(POLICY_SOURCES)
    assert SEGMENTERS.names() == sorted(SEGMENTER_NAMES)


def test_gripper_target_moves_every_object_point_by_the_camera_frame_motion():
    """A known object motion T_o (camera frame) -> the gripper target whose rigidly held object has every surface
    point where T_o puts it, checked point by point (independently of the T_a formula)."""
    rng = np.random.default_rng(0)
    for _ in range(20):
        T_bc, T_bo, T_og = _rand_pose(rng), _rand_pose(rng), _rand_pose(rng, 0.05)
        T_o = random_se3(rng, max_angle=0.3, max_trans=0.05)
        T_bg = T_bo @ T_og
        target = gripper_target(T_bg, T_bc, T_o)
        T_bo_new = target @ invert(T_og)  # the object rides with the gripper
        p_obj = rng.normal(scale=0.05, size=(10, 3))  # points in the object frame
        seen_now = transform_points(invert(T_bc) @ T_bo, p_obj)  # camera frame
        seen_next = transform_points(invert(T_bc) @ T_bo_new, p_obj)
        np.testing.assert_allclose(seen_next, transform_points(T_o, seen_now), atol=1e-10)


def test_fit_recovers_the_motion_of_a_field_with_outliers():
    rng = np.random.default_rng(1)
    K = make_K(90.0, 90.0, 39.5, 29.5)
    depth, mask = _box_depth()
    T_o = random_se3(rng, max_angle=0.05, max_trans=0.01)
    field = _field_of_motion(depth, mask, K, T_o)
    vs, us = np.nonzero(mask)
    bad = rng.random(vs.size) < 0.25
    field[1:, vs[bad], us[bad]] += rng.normal(scale=0.02, size=(3, int(bad.sum()))).astype(np.float32)
    fit = fit_object_motion(field, mask, K, ControlConfig(max_points=800), rng)
    np.testing.assert_allclose(fit.T_o, T_o, atol=2e-4)
    assert fit.n_points == 800 and fit.n_inliers > 0.6 * fit.n_points


def test_known_object_motion_through_the_field_gives_the_matching_gripper_target():
    """Field of a known motion -> fit -> T_a -> target equals the gripper pose that realises the motion."""
    rng = np.random.default_rng(2)
    K = make_K(90.0, 90.0, 39.5, 29.5)
    depth, mask = _box_depth()
    T_bc = _rand_pose(rng)
    T_bg = _rand_pose(rng)
    T_o = random_se3(rng, max_angle=0.08, max_trans=0.02)
    fit = fit_object_motion(_field_of_motion(depth, mask, K, T_o), mask, K, ControlConfig(), rng)
    expected = T_bc @ T_o @ invert(T_bc) @ T_bg
    np.testing.assert_allclose(gripper_target(T_bg, T_bc, fit.T_o), expected, atol=1e-6)


def test_field_pairs_drop_pixels_without_depth_and_subsample():
    K = make_K(90.0, 90.0, 39.5, 29.5)
    depth, mask = _box_depth()
    field = _field_of_motion(depth, mask, K, np.eye(4))
    field[0, 30, :] = 0.0
    P0, P1 = field_point_pairs(field, mask, K, 10_000, np.random.default_rng(0))
    assert P0.shape[0] == int((mask & (field[0] > 0)).sum())
    np.testing.assert_allclose(P0, P1)
    P0s, _ = field_point_pairs(field, mask, K, 50, np.random.default_rng(0))
    assert P0s.shape == (50, 3)


def test_too_few_points_or_no_consensus_is_no_action():
    rng = np.random.default_rng(3)
    K = make_K(90.0, 90.0, 39.5, 29.5)
    depth, mask = _box_depth()
    tiny = np.zeros_like(mask)
    tiny[30, 40:45] = True
    with pytest.raises(NoActionError, match="min_points"):
        fit_object_motion(_field_of_motion(depth, tiny, K, np.eye(4)), tiny, K, ControlConfig(), rng)
    noise = _field_of_motion(depth, mask, K, np.eye(4))
    noise[1:][:, mask] = rng.normal(scale=0.05, size=(3, int(mask.sum())))
    with pytest.raises(NoActionError):
        fit_object_motion(noise, mask, K, ControlConfig(min_inlier_frac=0.5), rng)


def test_scale_motion_is_a_screw_power():
    rng = np.random.default_rng(4)
    T = random_se3(rng, max_angle=0.5, max_trans=0.1)
    half = scale_motion(T, 0.5)
    np.testing.assert_allclose(half @ half, T, atol=1e-12)
    np.testing.assert_allclose(scale_motion(T, 1.0), T)


def test_path_deviation_is_distance_to_nearest_path_point():
    ref = np.stack([np.linspace(0, 1, 101), np.zeros(101), np.zeros(101)], axis=1)
    pos = np.array([[0.5, 0.03, 0.0], [0.2, 0.0, -0.04], [1.2, 0.0, 0.0]])
    np.testing.assert_allclose(path_deviation(pos, ref), [0.03, 0.04, 0.2], atol=1e-12)


def test_sim_segmenter_gives_an_empty_target_when_the_task_has_none():
    class Obs:
        masks = {"object": np.ones((4, 5), bool)}

    obj, tgt = SimMaskSegmenter("object", "target")(Obs())
    assert obj.all() and tgt.shape == (4, 5) and not tgt.any()
    with pytest.raises(KeyError, match="peg"):
        SimMaskSegmenter("peg", "target")(Obs())


def test_act_holds_when_the_policy_cannot_see_the_object():
    class Blind:
        def predict(self, obs, seed=0):
            Blind.seen_T_bc = obs.T_bc
            raise PolicyInputError("empty mask")

    class Obs:
        rgb = np.zeros((6, 8, 3), np.uint8)
        depth = np.zeros((6, 8), np.float32)
        masks = {"object": np.zeros((6, 8), bool)}
        K = make_K(10.0, 10.0, 3.5, 2.5)
        T_bc = np.eye(4)
        T_bg = make_T(np.eye(3), [0.1, 0.2, 0.3])

    loop = ClosedLoop(env=None, policy=Blind(), segmenter=SimMaskSegmenter(), control=ControlConfig())
    target, out, status = loop.act(Obs(), Obs.T_bg, np.random.default_rng(0), 0)
    assert status == "not_visible" and out is None
    np.testing.assert_array_equal(target, Obs.T_bg)
    assert Blind.seen_T_bc is Obs.T_bc          # the policy is told the camera pose (which way is up)


def test_action_agreement_of_a_motion_with_itself_and_its_opposite():
    from motionfield.evaluation.closed_loop import action_agreement, summarise_agreement

    T = make_T(so3_exp([0.0, 0.0, 0.1]), [0.01, 0.0, 0.0])
    c = np.array([0.0, 0.0, 0.5])
    cos, ratio, ang = action_agreement(T, T, c)
    assert cos == pytest.approx(1.0) and ratio == pytest.approx(1.0) and ang == pytest.approx(0.0, abs=1e-7)
    back = invert(T)
    cos, ratio, ang = action_agreement(back, T, c)
    assert cos < -0.99 and ang == pytest.approx(0.2)
    s = summarise_agreement([(1.0, 2.0, 0.0), (0.0, 4.0, np.pi), (np.nan, np.nan, 0.0)])
    assert s["action_cosine"] == 0.5 and s["action_gain"] == 3.0 and s["action_rot_err_deg"] == pytest.approx(60)
    assert summarise_agreement([])["action_cosine"] is None


def test_path_reference_locates_progress_and_the_demonstrated_motion():
    from motionfield.evaluation.closed_loop import PathReference
    from motionfield.sim.paths import Linear, Plan, Timed

    T0, T1 = np.eye(4), make_T(so3_exp([0.0, 0.0, 0.5]), [0.2, 0.0, 0.0])
    plan = Plan([Timed(Linear(T0, T1), 2.0)])
    ref = PathReference(plan, fps=10.0)
    assert ref.locate(plan.pose(1.0)) == pytest.approx(1.0, abs=0.011)
    assert ref.progress == pytest.approx(0.5, abs=0.01)
    off = plan.pose(1.0).copy()
    off[1, 3] += 0.01  # 1 cm beside the path: same progress
    assert ref.locate(off) == pytest.approx(1.0, abs=0.011)
    ref.locate(plan.pose(1.0))
    M = ref.demonstrated_motion()  # from the pose last located
    np.testing.assert_allclose(M @ plan.pose(1.0), plan.pose(1.1), atol=1e-9)
    assert ref.locate(T0) == 0.0 and ref.progress == pytest.approx(0.5, abs=0.01)  # progress does not go back


def test_path_reference_does_not_jump_to_a_turn_end_that_looks_like_its_start():
    """The wrench: a 370-deg turn in place ends 10 deg from its start, then lifts. A wrench turned 10 deg, or
    lifted off an unturned nut, is not the turn done."""
    from motionfield.evaluation.closed_loop import PathReference
    from motionfield.sim.paths import Linear, Plan, Timed

    pose = lambda deg, z=0.0: make_T(so3_exp([0.0, 0.0, np.radians(deg)]), [0.1, 0.0, z])
    turn = [Timed(Linear(pose(a), pose(a + 123.33)), 1.0) for a in (0.0, 123.33, 246.67)]
    plan = Plan([Timed(Linear(pose(0.0, 0.05), pose(0.0)), 0.5), *turn,
                 Timed(Linear(pose(370.0), pose(370.0, 0.05)), 0.5)])
    ref = PathReference(plan, fps=15.0)
    for _ in range(20):
        ref.locate(pose(10.0))                              # turned 10 deg and no further
    assert ref.progress < 0.2
    ref.locate(pose(10.0, 0.05))                            # lifted off: by pose alone the final lift, but
    assert ref.progress < 0.2                               # it has turned 10 deg, not 370
    for k in range(1, 61):                                  # moved along the path: it follows to the end
        ref.locate(plan.pose(k / 15.0))
    assert ref.progress == pytest.approx(1.0, abs=0.01)


def test_visible_centroid_is_the_mean_of_the_masks_points():
    from types import SimpleNamespace

    from motionfield.evaluation.closed_loop import visible_centroid
    from motionfield.geometry import unproject

    K = np.array([[100.0, 0, 15.5], [0, 100.0, 11.5], [0, 0, 1]])
    depth = np.full((24, 32), 0.5, np.float32)
    m = np.zeros((24, 32), bool)
    m[2:6, 20:30] = True
    pose = make_T(np.eye(3), [0.0, 0.0, 0.4])
    obs = SimpleNamespace(depth_clean=depth, masks={"object": m}, poses={"object": pose}, K=K)
    v, u = np.nonzero(m)
    want = unproject(np.stack([u, v], 1).astype(float), np.full(u.size, 0.5), K).mean(0)
    np.testing.assert_allclose(visible_centroid(obs, "object"), want, atol=1e-9)
    assert visible_centroid(obs, "object")[0] > 0.04           # right of the optical axis, not the origin
    obs.masks["object"] = np.zeros_like(m)
    np.testing.assert_allclose(visible_centroid(obs, "object"), [0.0, 0.0, 0.4])


def test_smoothing_keeps_a_constant_motion_and_damps_alternating_noise():
    loop = ClosedLoop(env=None, policy=None, segmenter=SimMaskSegmenter(), control=ControlConfig(smoothing=0.6))
    T = make_T(so3_exp([0.0, 0.02, 0.0]), [0.003, 0.0, 0.001])
    for _ in range(3):
        np.testing.assert_allclose(loop._smooth(T), T, atol=1e-12)
    loop._twist = None
    a, b = make_T(np.eye(3), [0.004, 0, 0]), make_T(np.eye(3), [-0.004, 0, 0])
    out = [loop._smooth(x)[0, 3] for x in (a, b) * 5]
    assert abs(out[-1]) < 0.3 * 0.004


def test_relative_threshold_accepts_a_noisy_field_of_a_large_motion():
    """A 5 cm motion with 4 mm per-pixel noise: the 3 mm absolute threshold finds no consensus, a threshold
    relative to the motion does, and the fit is the motion."""
    rng = np.random.default_rng(4)
    K = make_K(90.0, 90.0, 39.5, 29.5)
    depth, mask = _box_depth()
    T_o = make_T(so3_exp([0.0, 0.05, 0.0]), [0.05, 0.0, 0.0])
    field = _field_of_motion(depth, mask, K, T_o)
    field[1:][:, mask] += rng.normal(scale=0.004, size=(3, int(mask.sum()))).astype(np.float32)
    with pytest.raises(NoActionError):
        fit_object_motion(field, mask, K, ControlConfig(min_inlier_frac=0.5, ransac_rel_threshold=0.0), rng)
    fit = fit_object_motion(field, mask, K, ControlConfig(min_inlier_frac=0.5, ransac_rel_threshold=0.3), rng)
    np.testing.assert_allclose(fit.T_o[:3, 3], T_o[:3, 3], atol=3e-3)


def test_act_executes_gain_over_horizon_of_the_predicted_motion():
    """A policy predicting the motion 4 frames ahead: one control step commands T_o ** (gain / 4)."""
    from motionfield.policy.policy import PolicyOutput

    K = make_K(90.0, 90.0, 39.5, 29.5)
    depth, mask = _box_depth()
    T_o = make_T(so3_exp([0.0, 0.0, 0.2]), [0.04, 0.0, 0.0])

    class Ahead:
        horizon_frames = 4

        def predict(self, obs, seed=0):
            return PolicyOutput(field=_field_of_motion(depth, mask, K, T_o), mask=mask)

    class Obs:
        rgb = np.zeros((*depth.shape, 3), np.uint8)
        masks = {"object": mask}
        T_bc = np.eye(4)
        T_bg = np.eye(4)

    Obs.depth, Obs.K = depth, K
    for gain in (1.0, 2.0):
        loop = ClosedLoop(env=None, policy=Ahead(), segmenter=SimMaskSegmenter(), control=ControlConfig(gain=gain))
        target, _, status = loop.act(Obs(), np.eye(4), np.random.default_rng(0), 0)
        assert status == "move" and loop.horizon == 4
        np.testing.assert_allclose(target, scale_motion(T_o, gain / 4), atol=1e-6)
    # never more than the whole prediction: gain 5 over 4 frames, or gain 2 on a one-frame field, executes T_o
    for gain, horizon in ((5.0, 4), (2.0, 1)):
        Ahead.horizon_frames = horizon
        loop = ClosedLoop(env=None, policy=Ahead(), segmenter=SimMaskSegmenter(), control=ControlConfig(gain=gain))
        target, _, _ = loop.act(Obs(), np.eye(4), np.random.default_rng(0), 0)
        np.testing.assert_allclose(target, T_o, atol=1e-6)
