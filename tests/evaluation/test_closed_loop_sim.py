"""The loop in the simulated world: the frame algebra against the simulator's camera, and a ground-truth-field
policy (test double of a perfect policy) solving a task in closed loop."""
import numpy as np
import pytest

from motionfield.evaluation.closed_loop import ClosedLoop, SimMaskSegmenter, gripper_target
from motionfield.evaluation.config import ControlConfig
from motionfield.evaluation.reference import GroundTruthFieldPolicy
from motionfield.geometry import make_T, rotation_angle
from motionfield.sim.config import SimConfig
from motionfield.sim.env import make_task


@pytest.fixture(scope="module")
def rotate_env():
    env = make_task("rotate", SimConfig())
    yield env
    env.close()


def test_camera_frame_motion_moves_the_held_object_as_seen_by_the_camera(rotate_env):
    """Command T_a(T_o) for a known camera-frame motion (up in the image and towards the camera, plus a turn
    about the camera's optical axis); the object's pose in the simulator's camera frame changes by T_o."""
    env = rotate_env
    obs = env.reset(100000, agent="robot")
    lifted = obs.T_bg.copy()
    lifted[2, 3] += 0.05  # off the table first: the test motion must not run into it
    for _ in range(4):
        obs = env.step_to(lifted)
    T_co0 = obs.poses["object"]
    ang = np.radians(8.0)
    R = np.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]])
    c = T_co0[:3, 3]
    T_o = make_T(R, c - R @ c + np.array([0.0, -0.02, -0.01]))  # rotate about the object's centre, then shift
    target = gripper_target(obs.T_bg, obs.T_bc, T_o)
    for _ in range(5):  # the target is within the step limits; extra steps let the weld settle
        obs = env.step_to(target)
    expected = T_o @ T_co0
    got = obs.poses["object"]
    assert np.linalg.norm(got[:3, 3] - expected[:3, 3]) < 1.5e-3
    assert float(rotation_angle(got[:3, :3].T @ expected[:3, :3])) < np.radians(1.0)


@pytest.mark.slow
def test_ground_truth_field_policy_solves_rotate_in_closed_loop(rotate_env):
    env = rotate_env
    loop = ClosedLoop(env, GroundTruthFieldPolicy(env), SimMaskSegmenter("object", "target"), ControlConfig())
    r = loop.run_episode(100000, factor=1.5, record=True)
    assert r.success, r.summary()
    assert r.steps_to_success is not None and r.steps_to_success <= r.step_limit
    assert r.path_dev_mean_m < 0.005
    assert r.frames is not None and r.frames.shape[0] == r.steps + 1 and r.frames.dtype == np.uint8
