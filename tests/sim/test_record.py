"""Recording stages on the smoke preset: project-format videos with masks, poses, clean depth, T_bc, meta;
deterministic per seed; written atomically."""
import json

import numpy as np
import pytest

from motionfield.sim.env import make_task
from motionfield.sim.record import episode_seed, record_demo, run_demos, run_waving, video_stats
from motionfield.stage import run_stage
from motionfield.video.io import read_video


def test_episode_seeds_differ_by_purpose_and_index():
    seeds = {episode_seed(0, p, t, i) for p in ("demos", "eval") for t in ("rotate", "push") for i in range(3)}
    assert len(seeds) == 12 and all(0 <= s < 2**31 for s in seeds)
    assert episode_seed(0, "demos", "rotate", 1) == episode_seed(0, "demos", "rotate", 1)


def test_record_demo_is_a_complete_video(smoke_sim):
    env = make_task("rotate", smoke_sim)
    v = record_demo(env, seed=3, name="rotate_x", episode=0)
    assert v.meta["success"] and v.meta["task"] == "rotate" and v.meta["agent"] == "hand"
    t, h, w = v.depth.shape
    assert v.rgb.shape == (t, h, w, 3) and t == env.num_demo_frames
    assert set(v.masks) == {"object", "target"} == set(v.poses)
    assert v.depth_clean.shape == (t, h, w) and v.T_bc.shape == (4, 4)
    # poses are T_co: the object's origin projects inside (or next to) its mask where it is visible
    from motionfield.geometry import project
    uv = project(v.poses["target"][0, :3, 3], v.K)
    ys, xs = np.nonzero(v.masks["target"][0])
    assert xs.min() - 2 <= uv[0] <= xs.max() + 2 and ys.min() - 2 <= uv[1] <= ys.max() + 2
    s = video_stats(v)
    assert 0 < s["object_hole_frac"] < 0.6 and s["object_visible_frac"] > 0.5
    v2 = record_demo(env, seed=3, name="rotate_x", episode=0)
    np.testing.assert_array_equal(v.rgb, v2.rgb)
    np.testing.assert_array_equal(v.depth, v2.depth)
    env.close()


@pytest.mark.slow
def test_record_demos_stage(tmp_path):
    m = run_stage("record_demos", run_demos, overrides=["demos.task=push"], preset="smoke", root=tmp_path)
    assert m["num_demos"] == 1 and m["retries"] == 0
    folder = tmp_path / "data/demos/push"
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["task"] == "push" and len(manifest["episodes"]) == 1
    v = read_video(folder / manifest["episodes"][0]["name"])
    assert v.meta["success"] and set(v.masks) == {"object", "box", "goal", "target"} and v.depth_clean is not None
    assert v.T_bc is not None and v.fps == 10.0
    assert not [p for p in (tmp_path / "data/demos").iterdir() if p.name.startswith(".")]   # no temp left


@pytest.mark.slow
def test_record_waving_stage(tmp_path):
    m = run_stage("record_waving", run_waving, preset="smoke", root=tmp_path)
    assert m["num_videos"] == 2
    manifest = json.loads((tmp_path / "data/waving/manifest.json").read_text())
    v = read_video(tmp_path / "data/waving" / manifest["videos"][0]["name"])
    assert set(v.masks) == {"object"} and set(v.poses) == {"object", "gripper"}
    assert v.meta["agent"] == "robot" and v.num_frames == manifest["num_frames"]
    # the object is rigidly held: its pose in the gripper frame is constant
    T_go = np.linalg.inv(v.poses["gripper"]) @ v.poses["object"]
    np.testing.assert_allclose(T_go, np.broadcast_to(T_go[0], T_go.shape), atol=1e-6)
    # and it moves
    assert np.linalg.norm(v.poses["object"][-1, :3, 3] - v.poses["object"][0, :3, 3]) > 0.005


def test_failed_demos_are_retried_with_the_next_seed(smoke_sim, monkeypatch):
    from motionfield.sim import env as env_mod
    from motionfield.sim.record import record_successful_demo

    env = make_task("insert", smoke_sim)
    calls = {"n": 0}
    real = env_mod.TaskEnv.success

    def flaky(self):
        calls["n"] += 1
        return calls["n"] > 1 and real(self)

    monkeypatch.setattr(env_mod.TaskEnv, "success", flaky)
    video, failed = record_successful_demo(env, run_seed=0, index=0, retries_left=2)
    assert video.meta["attempt"] == 1 and len(failed) == 1
    assert video.meta["seed"] == episode_seed(0, "demos", "insert", 0, 1) != failed[0]["seed"]
    monkeypatch.setattr(env_mod.TaskEnv, "success", lambda self: False)
    with pytest.raises(RuntimeError, match="max_retries"):
        record_successful_demo(env, run_seed=0, index=0, retries_left=0)
    env.close()
