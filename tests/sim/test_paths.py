"""Timed paths and the demonstrator's motion: minimum-jerk profiles, speed variation, tremor."""
import numpy as np
import pytest

from motionfield.geometry import rotation_angle, so3_exp
from motionfield.sim.config import HandConfig
from motionfield.sim.hand import Move, Tremor, humanize
from motionfield.sim.paths import Curve, Hold, Linear, Plan, Screw, Timed, min_jerk, pose, slerp_R, time_warp
from motionfield.sim.robot import along_screw, screw_motion


def _T(rv, t):
    return pose(so3_exp(np.asarray(rv, float)), t)


def test_min_jerk_profile():
    t = np.linspace(0, 1, 1001)
    s = min_jerk(t)
    assert s[0] == 0 and s[-1] == pytest.approx(1.0) and np.all(np.diff(s) >= 0)
    v = np.gradient(s, t)
    assert abs(v[0]) < 1e-2 and abs(v[-1]) < 1e-2 and v.max() == pytest.approx(1.875, rel=1e-3)


@pytest.mark.parametrize("a", [-0.9, -0.3, 0.0, 0.5, 0.9])
def test_time_warp_is_monotone_onto(a):
    w = time_warp(np.linspace(0, 1, 501), a)
    assert w[0] == 0 and w[-1] == pytest.approx(1.0) and np.all(np.diff(w) > 0)
    with pytest.raises(ValueError):
        time_warp(0.5, 1.0)


def test_segments_start_and_end_where_they_should():
    T0, T1 = _T([0.1, -0.2, 0.3], [0.1, 0.2, 0.3]), _T([0.0, 0.5, 0.0], [0.3, 0.0, 0.1])
    lin = Linear(T0, T1, bulge=np.array([0.0, 0.0, 0.02]))
    np.testing.assert_allclose(lin.pose_at(0.0), T0, atol=1e-9)
    np.testing.assert_allclose(lin.pose_at(1.0), T1, atol=1e-9)
    np.testing.assert_allclose(lin.pose_at(0.5)[2, 3], 0.2 + 0.02, atol=1e-9)
    np.testing.assert_allclose(slerp_R(T0[:3, :3], T1[:3, :3], 0.5), lin.pose_at(0.5)[:3, :3], atol=1e-9)
    screw = Screw(T0, np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]), -2 * np.pi)
    for s in (0.25, 0.5, 0.9):
        P = screw.pose_at(s)
        assert np.linalg.norm(P[:2, 3]) == pytest.approx(np.linalg.norm(T0[:2, 3]))   # stays on the circle
        assert P[2, 3] == pytest.approx(T0[2, 3])
    np.testing.assert_allclose(screw.T1, T0, atol=1e-9)                               # a full round
    pts = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0]])
    cur = Curve(T0, pts)
    np.testing.assert_allclose(cur.T1[:3, 3] - T0[:3, 3], pts[-1], atol=1e-12)
    np.testing.assert_allclose(cur.point_at(0.25), [0.05, 0, 0], atol=1e-12)


def test_plan_is_continuous_and_timed():
    T0, T1, T2 = _T([0, 0, 0], [0, 0, 0]), _T([0, 0, 1.0], [0.1, 0, 0]), _T([0, 0, 1.0], [0.1, 0.1, 0])
    plan = Plan([Timed(Linear(T0, T1), 1.0, 0.3), Timed(Hold(T1), 0.5), Timed(Linear(T1, T2), 2.0, -0.2)])
    assert plan.duration == pytest.approx(3.5)
    np.testing.assert_allclose(plan.pose(-1.0), T0, atol=1e-12)
    np.testing.assert_allclose(plan.pose(1.2), T1, atol=1e-9)
    np.testing.assert_allclose(plan.pose(10.0), T2, atol=1e-9)
    P = plan.sample(100.0)
    steps = np.linalg.norm(np.diff(P[:, :3, 3], axis=0), axis=1)
    assert steps.max() < 0.1 * 1.875 * 1.3 / 100 * 1.1            # no jumps: bounded by the peak speed
    assert len(P) == 351


def test_humanize_varies_speed_but_keeps_the_path():
    T0, T1 = _T([0, 0, 0], [0, 0, 0]), _T([0, 0, 1.0], [0.2, 0, 0])
    moves = [Move(Linear(T0, T1), 1.0, free=True), Move(Linear(T1, T0), 1.0)]
    cfg = HandConfig(speed=2.0, speed_jitter=0.0, segment_jitter=0.0, pause_s=[0.0, 0.0], via_offset_m=0.0)
    plan = humanize(moves, np.random.default_rng(0), cfg)
    assert plan.duration == pytest.approx(1.0)
    durations = []
    for seed in range(5):
        p = humanize(moves, np.random.default_rng(seed), HandConfig())
        np.testing.assert_allclose(p.pose(0.0), T0, atol=1e-9)
        np.testing.assert_allclose(p.pose(p.duration), T0, atol=1e-9)
        durations.append(p.duration)
    assert np.ptp(durations) > 0.05                                 # speed differs per episode


def test_an_aimed_move_is_missed_then_corrected_only_when_asked():
    T0, T1 = _T([0, 0, 0], [0, 0, 0.1]), _T([0, 0, 0.5], [0.2, 0, 0.05])
    moves = [Move(Linear(T0, T1), 1.0, aim=True), Move(Linear(T1, T0), 1.0)]
    lo, hi, yaw = 0.004, 0.008, 5.0
    cfg = HandConfig(correction_prob=1.0, correction_offset_m=[lo, hi], correction_yaw_deg=yaw, pause_s=[0.05, 0.1])
    unaimed = [Move(m.segment, m.duration) for m in moves]
    clean = humanize(unaimed, np.random.default_rng(3), HandConfig(pause_s=[0.05, 0.1]))
    # corrections=False (the robot's reference path) and correction_prob=0 (the default) draw no extra random
    # number: the plan is the one of the same moves unaimed
    for p in (humanize(moves, np.random.default_rng(3), cfg, corrections=False),
              humanize(moves, np.random.default_rng(3), HandConfig(pause_s=[0.05, 0.1]))):
        assert p.duration == clean.duration
        np.testing.assert_allclose(p.sample(50.0), clean.sample(50.0), atol=0)
    for seed in range(4):
        plan = humanize(moves, np.random.default_rng(seed), cfg)
        assert len(plan.pieces) == 5                         # aim, pause at the miss, correct, pause, return
        miss = plan.pieces[1].segment.pose_at(0.0)           # where the aim ended (held)
        np.testing.assert_allclose(plan.pieces[0].segment.pose_at(1.0), miss, atol=1e-12)
        assert lo - 1e-9 <= np.linalg.norm(miss[:2, 3] - T1[:2, 3]) <= hi + 1e-9
        assert miss[2, 3] == pytest.approx(T1[2, 3])
        turn = rotation_angle(miss[:3, :3] @ T1[:3, :3].T)
        assert turn <= np.radians(yaw) + 1e-9
        np.testing.assert_allclose((miss[:3, :3] @ T1[:3, :3].T)[2], [0, 0, 1], atol=1e-9)   # about the vertical
        np.testing.assert_allclose(plan.pieces[2].segment.pose_at(1.0), T1, atol=1e-9)     # then the true end
        np.testing.assert_allclose(plan.pose(plan.duration), T0, atol=1e-9)
    for bad in ({"correction_prob": 1.5}, {"correction_offset_m": [0.01, 0.003]}, {"correction_yaw_deg": 90.0},
                {"correction_s": 0.0}):
        with pytest.raises(ValueError, match="sim.hand.correction"):
            HandConfig(**bad)


def test_tremor_is_seven_hertz_with_the_configured_peak():
    tr = Tremor(np.random.default_rng(0), freq_hz=7.0, bandwidth_hz=1.0, peak_acc=0.1, peak_ang_acc=1.0,
                horizon=4.0)
    t = np.arange(0, 4.0, 1 / 500)
    acc = tr.acceleration(t)
    assert np.linalg.norm(acc, axis=1).max() == pytest.approx(0.1, rel=1e-6)
    spec = np.abs(np.fft.rfft(acc[:, 0]))
    f = np.fft.rfftfreq(len(t), 1 / 500)
    assert 6.0 <= f[np.argmax(spec)] <= 8.0
    d = np.array([tr.offset(x)[0] for x in t])
    assert np.abs(d).max() < 2e-4                                   # ~50 micrometres: physiological tremor
    # finite differences of the displacement give the analytic acceleration
    fd = np.diff(d[:, 0], 2) * 500**2
    np.testing.assert_allclose(fd, acc[1:-1, 0], atol=2e-3)


def test_screw_motion_follows_the_screw_and_clamps():
    from motionfield.geometry import invert
    A = _T([0.0, 0.0, 0.3], [0.3, 0.1, 0.05])
    # a turn about a vertical axis through (0.2, 0, 0): intermediate poses stay on the circle
    turn = pose(so3_exp(np.array([0.0, 0.0, 1.2])), [0.0, 0.0, 0.0])
    about = pose(np.eye(3), [0.2, 0.0, 0.0]) @ turn @ pose(np.eye(3), [-0.2, 0.0, 0.0])
    B = about @ A
    xi = screw_motion(A, B, 1.0, 10.0)
    np.testing.assert_allclose(along_screw(A, xi, 1.0), B, atol=1e-9)
    r0 = np.linalg.norm(A[:2, 3] - [0.2, 0.0])
    for s in (0.3, 0.6):
        assert np.linalg.norm(along_screw(A, xi, s)[:2, 3] - [0.2, 0.0]) == pytest.approx(r0)
    # limits
    C = along_screw(A, screw_motion(A, B, 1.0, np.radians(30)), 1.0)
    assert np.degrees(rotation_angle(C @ invert(A))) == pytest.approx(30.0)
    D = along_screw(A, screw_motion(A, pose(A[:3, :3], A[:3, 3] + [0.3, 0, 0]), 0.05, 1.0), 1.0)
    np.testing.assert_allclose(D[:3, 3], A[:3, 3] + [0.05, 0, 0], atol=1e-12)
