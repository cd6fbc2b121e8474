"""Every registered task: build, reset, the hand's demo and the robot's scripted solution succeed, doing nothing
fails; observations have the documented shapes and no NaN; the robot's contacts act on the world."""
import numpy as np
import pytest

from motionfield.sim.env import make_task
from motionfield.sim.tasks import TASKS


def check_obs(obs, env):
    h, w = env.cfg.camera.height, env.cfg.camera.width
    assert obs.rgb.shape == (h, w, 3) and obs.rgb.dtype == np.uint8
    assert obs.depth.shape == (h, w) and obs.depth.dtype == np.float32
    assert obs.depth_clean.shape == (h, w) and np.isfinite(obs.depth).all() and np.isfinite(obs.depth_clean).all()
    assert (obs.depth >= 0).all() and (obs.depth_clean > 0).all()          # the table fills the view
    assert set(obs.masks) == set(env.task.relevant) == set(obs.poses)
    for m in obs.masks.values():
        assert m.shape == (h, w) and m.dtype == bool
    for T in (*obs.poses.values(), obs.T_bg, obs.T_bc):
        assert T.shape == (4, 4) and np.isfinite(T).all()
    np.testing.assert_allclose(obs.T_bc, env.T_bc, atol=1e-7)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(TASKS))
def test_task_demo_scripted_robot_and_idle(name, smoke_sim):
    env = make_task(name, smoke_sim)
    # the human demonstration succeeds
    obs = env.reset(seed=1, agent="hand")
    check_obs(obs, env)
    seen = []
    while not env.demo_done:
        obs = env.step_demo()
        seen.append(obs.masks["object"].any())
    check_obs(obs, env)
    assert env.success(), env.metrics()
    assert np.mean(seen) > 0.5 and len(seen) + 1 == env.num_demo_frames
    # the robot following the same path through step_to succeeds
    env.reset(seed=1, agent="robot")
    for k in range(1, env.num_demo_frames):
        obs = env.step_to(env.demo_target(k / env.fps))
    check_obs(obs, env)
    assert env.success(), env.metrics()
    # the gripper tracks its targets: the object follows the plan closely
    err = np.linalg.norm(env.object_pose()[:3, 3] - env.plan.pose(env.time)[:3, 3])
    assert err < 0.01, err
    # doing nothing fails
    env.reset(seed=1, agent="robot")
    assert not env.success()
    for _ in range(5):
        env.step_to(env.holder_target())
    assert not env.success(), env.metrics()
    env.close()


def test_episodes_are_deterministic_per_seed(smoke_sim):
    env = make_task("push", smoke_sim)
    runs = []
    for _ in range(2):
        frames = [env.reset(seed=7, agent="hand")]
        for _ in range(4):
            frames.append(env.step_demo())
        runs.append(frames)
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.depth, b.depth)
        np.testing.assert_array_equal(a.poses["box"], b.poses["box"])
    other = env.reset(seed=8, agent="hand")
    assert not np.array_equal(other.rgb, runs[0][0].rgb)
    env.close()


def test_push_target_shows_box_and_goal(smoke_sim):
    env = make_task("push", smoke_sim)
    obs = env.reset(seed=0, agent="robot")
    assert (obs.masks["box"] & obs.masks["target"]).sum() == obs.masks["box"].sum() > 0
    assert (obs.masks["goal"] & ~obs.masks["box"]).sum() > 0 and not (obs.masks["target"] & obs.masks["object"]).any()
    np.testing.assert_allclose(obs.poses["target"], obs.poses["box"])
    env.close()


def test_hand_and_gripper_are_never_in_the_masks(smoke_sim):
    env = make_task("rotate", smoke_sim)
    for agent in ("hand", "robot"):
        env.reset(seed=0, agent=agent)
        w = env.world
        holder_geoms = np.flatnonzero(w.model.geom_bodyid == w.holder)
        assert len(holder_geoms) > 3 and not w._label_geoms[:, holder_geoms + 1].any()
    env.close()


def test_robot_contacts_act_on_the_world(smoke_sim):
    """A peg pressed onto the slot's rim next to the hole stops there; lined up with the hole it goes in."""
    env = make_task("insert", smoke_sim)
    env.reset(seed=2, agent="robot")
    info, c = env.layout.info, env.task.cfg
    top = c.slot_m[1]

    def peg_pose(xy, z_bottom):
        T = env.plan.pose(env.plan.duration)            # inserted pose (aligned yaw)
        T = T.copy()
        T[:2, 3] = xy
        T[2, 3] = z_bottom + c.peg_m[1] / 2
        return T

    yaw = info["slot_yaw"]
    rim = info["slot_xy"] + 0.025 * np.array([np.cos(yaw), np.sin(yaw)])   # on the wall, next to the hole
    for z in np.linspace(top + 0.05, top - 0.03, 25):     # move above the rim, then push 3 cm "into" it
        env.step_to(peg_pose(rim, z) @ env.T_og)
    bottom = env.object_pose()[2, 3] - c.peg_m[1] / 2
    assert bottom > top - 0.002, bottom                   # blocked by the rim (soft contact: < 2 mm)
    assert not env.success()
    lag = np.linalg.norm(env.holder_pose()[:3, 3] - env.holder_target()[:3, 3])
    assert lag > 0.02                                     # the gripper stays behind its target instead
    env.close()


def test_unknown_task_and_agent_fail_clearly(smoke_sim):
    with pytest.raises(KeyError, match="unknown task 'fly'"):
        make_task("fly", smoke_sim)
    env = make_task("rotate", smoke_sim)
    with pytest.raises(ValueError, match="agent='dog'"):
        env.reset(0, agent="dog")
    with pytest.raises(RuntimeError, match="reset"):
        env.step_to(np.eye(4))


def test_distractors_and_appearance(smoke_sim):
    """Distractors stand on the table away from the task's objects and stay out of the masks; another
    appearance seed changes the look, not the episode."""
    smoke_sim.distractors = 3
    env = make_task("rotate", smoke_sim)
    obs = env.reset(seed=4, agent="robot")
    w = env.world
    for i in range(3):
        P = w.body_pose(f"distractor{i}")
        assert P[2, 3] == pytest.approx(0.0)
        assert np.linalg.norm(env.layout.keepout - P[:2, 3], axis=1).min() > 0.079
    smoke_sim.distractors = 0
    smoke_sim.appearance_seed = 5
    other = make_task("rotate", smoke_sim)
    obs2 = other.reset(seed=4, agent="robot")
    assert not np.array_equal(obs.rgb, obs2.rgb)
    np.testing.assert_allclose(obs.poses["object"], obs2.poses["object"], atol=1e-9)
    env.close()
    other.close()


@pytest.mark.parametrize("name", sorted(TASKS))
def test_layout_yaws_stay_in_sim_layout_yaw_deg(name, smoke_sim):
    import dataclasses

    env = make_task(name, dataclasses.replace(smoke_sim, layout_yaw_deg=[10.0, 20.0]))
    task, drawn = env.task, []
    draw = task.draw_yaw
    task.draw_yaw = lambda rng: drawn.append(draw(rng)) or drawn[-1]
    for seed in range(20):
        task.sample_layout(np.random.default_rng(seed))
    assert len(drawn) >= 20                                   # every layout draws its absolute yaws here
    assert np.all((np.degrees(drawn) >= 10.0) & (np.degrees(drawn) <= 20.0))
    full = TASKS[name](getattr(smoke_sim.tasks, name), yaw_deg=(-180.0, 180.0))
    assert full.draw_yaw(np.random.default_rng(3)) == np.random.default_rng(3).uniform(-np.pi, np.pi)


def test_track_pen_starts_beside_the_cable_so_the_approach_never_crosses_it():
    # `start: side` (the default): the approach ends at the cable's first point from across its heading, so no
    # demonstrated motion passes over the cable against the tracing direction; `anywhere` (the old rule) often does
    import motionfield.sim.tasks.track as tr

    def crossings(start):
        task = TASKS["track"](tr.TrackConfig(start=start), yaw_deg=(-30, 30))
        n = 0
        for i in range(200):
            lay = task.sample_layout(np.random.default_rng(i))
            pts, p0 = lay.info["points"], lay.object_start[:2, 3]
            assert tr.nearest_on_polyline(p0, pts)[0] > task.cfg.start_clearance_m
            path = np.linspace(p0, pts[0, :2], 50)[:-5]           # the tip's approach, short of the start point
            n += np.min(np.linalg.norm(path[:, None] - pts[None, 8:, :2], axis=2)) < 0.03
        return n

    assert crossings("side") == 0
    assert crossings("anywhere") > 60
    with pytest.raises(ValueError, match="sim.tasks.track.start"):
        tr.TrackConfig(start="behind")


@pytest.mark.slow
def test_track_metrics_say_which_part_of_the_skill_an_episode_missed(smoke_sim):
    # the demo points the pen down at its pitch, brings the tip over the cable and keeps the spot on it; a
    # robot that stands still leaves the pen lying where it started, >= start_clearance_m from the cable
    env = make_task("track", smoke_sim)
    c = env.task.cfg
    env.reset(seed=1, agent="hand")
    while not env.demo_done:
        env.step_demo()
    demo = env.metrics()
    assert demo["coverage"] >= c.min_coverage and demo["max_pitch_deg"] >= c.pitch_deg[0] - 1.0
    assert demo["closest_tip_m"] < c.lateral_tol_m and demo["spot_on_cable"] > 0.6
    env.reset(seed=1, agent="robot")
    for _ in range(5):
        env.step_to(env.holder_target())
    idle = env.metrics()
    assert idle["max_pitch_deg"] < 5.0 and idle["spot_on_cable"] == 0.0 and idle["coverage"] == 0.0
    assert c.start_clearance_m - 0.01 < idle["closest_tip_m"] < 1.0
    env.close()


def test_wrench_demo_ends_engaged_without_the_lift_and_insert_aims_its_entry():
    import motionfield.sim.tasks.insert as ins
    import motionfield.sim.tasks.wrench as wr

    for lift in (True, False):
        task = TASKS["wrench"](wr.WrenchConfig(lift=lift), yaw_deg=(-30, 30))
        moves = task.moves(task.sample_layout(np.random.default_rng(0)))
        assert len(moves) == (4 if lift else 3)
        end = moves[-1].segment.pose_at(1.0)
        assert end[2, 3] == pytest.approx(task._nut_z + (0.035 if lift else 0.0))   # lifted, or still engaged
    task = TASKS["insert"](ins.InsertConfig(), yaw_deg=(-30, 30))
    moves = task.moves(task.sample_layout(np.random.default_rng(0)))
    assert [m.aim for m in moves] == [False, False, True, False]   # the alignment above the hole


@pytest.mark.slow
def test_the_robots_reference_path_has_no_correction(smoke_sim):
    smoke_sim.hand.correction_prob = 1.0
    env = make_task("insert", smoke_sim)
    env.reset(seed=2, agent="hand")
    demo = len(env.plan.pieces)
    env.reset(seed=2, agent="robot")
    assert demo == len(env.plan.pieces) + 2                     # the miss's hold and the correction
    robot = env.plan.sample(env.fps)
    smoke_sim.hand.correction_prob = 0.0
    plain = make_task("insert", smoke_sim)
    plain.reset(seed=2, agent="robot")
    np.testing.assert_allclose(robot, plain.plan.sample(plain.fps), atol=0)   # the path without corrections
    env.close()
    plain.close()


@pytest.mark.slow
def test_insert_reports_the_pegs_yaw_off_the_hole(smoke_sim):
    env = make_task("insert", smoke_sim)
    env.reset(seed=3, agent="hand")
    start = env.metrics()["yaw_err_deg"]
    assert env.task.cfg.min_yaw_change_deg - 0.5 <= start <= 45.5    # the layout's drawn yaw change
    while not env.demo_done:
        env.step_demo()
    assert env.success() and env.metrics()["yaw_err_deg"] < 2.0
    info = env.task.layout.info
    info["slot_yaw"] += np.pi / 2                                      # a square hole: modulo 90 deg
    assert env.metrics()["yaw_err_deg"] < 2.0
    info["slot_yaw"] += np.radians(40.0)
    assert env.metrics()["yaw_err_deg"] == pytest.approx(40.0, abs=2.0)
    env.close()
