"""Label and policy diagnostics (``python -m motionfield.policy.diagnostics``) on the synthetic videos, whose
square turns 0.05 rad about the camera's optical axis (their T_bc is the identity: the world's vertical) and
slides towards the target at every frame."""
import dataclasses
import json

import numpy as np
import pytest

from motionfield.policy.config import PolicyConfig
from motionfield.policy.data import build_frameset
from motionfield.policy.diagnostics import YAWING_DEG, compare_labels, frame_twists, main, span_mask
from tests.policy import fake

CFG = PolicyConfig(horizon=1)


@pytest.fixture(scope="module")
def frames():
    return build_frameset([fake.make_video(f"ep{i}", i, frames=6) for i in range(3)], CFG)


@pytest.fixture(scope="module")
def frames2():
    """Labels two frames ahead (composed): 5.7 deg turns, but the last frame of each video has one span left."""
    return build_frameset([fake.make_video(f"ep{i}", i, frames=6) for i in range(3)], PolicyConfig(horizon=2))


def _with_motion(fs, scale):
    field = fs.field.copy()
    field[:, 1:] *= scale
    return dataclasses.replace(fs, field=field)


def test_frame_twists_read_the_videos_rigid_motion(frames):
    tw = frame_twists(frames, batch_size=5)                       # several batches
    np.testing.assert_allclose(tw["yaw_deg"], np.degrees(0.05), rtol=0.02)   # labels resampled into the view
    assert np.abs(tw["tilt_deg"]).max() < 0.1
    # the fit moves the labeled pixels' centroid by their mean motion
    m = frames.valid[:, None]
    mean_motion = (frames.field[:, 1:] * m).sum(axis=(2, 3)) / m.sum(axis=(2, 3))
    np.testing.assert_allclose(tw["translation_mm"], mean_motion * 1000.0, atol=1e-3)
    np.testing.assert_array_equal(tw["pixels"], frames.valid.sum(axis=(1, 2)))
    few = frames.valid.copy()                                     # frame 0: two labeled pixels; frame 1: none
    few[0] = False
    few[0].flat[np.flatnonzero(frames.valid[0])[:2]] = True
    few[1] = False
    tw2 = frame_twists(dataclasses.replace(frames, valid=few))
    assert not tw2["yaw_deg"][:2].any() and not tw2["tilt_deg"][:2].any() and not tw2["translation_mm"][:2].any()
    np.testing.assert_allclose(tw2["yaw_deg"][2:], tw["yaw_deg"][2:])


def test_frame_twists_split_yaw_and_tilt_about_the_videos_up(frames):
    """The square turns about the optical axis; with the world's up tilted away from it, part of that turn is yaw
    (its component along up) and the rest tilt."""
    up = np.array([0.0, -0.6, 0.8])
    tw = frame_twists(dataclasses.replace(frames, up=np.tile(up, (len(frames), 1))))
    rotvec = np.degrees(0.05) * np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(tw["yaw_deg"], rotvec @ up, rtol=0.02)
    np.testing.assert_allclose(tw["tilt_deg"], np.tile(rotvec - (rotvec @ up) * up, (len(frames), 1)), atol=0.06)
    assert np.abs(tw["tilt_deg"] @ up).max() < 1e-9                # the tilt has no part about up


def test_compare_labels_finds_the_gain_and_sign(frames2):
    frames = frames2
    same = compare_labels(frames, frames)
    assert same["frames_common"] == len(frames) == same["turning_frames"] + 3
    assert same["yaw_gain"] == pytest.approx(1.0) and same["yaw_sign_agreement"] == 1.0
    assert same["yaw_err_deg"] < 1e-6 and same["tilt_err_deg"] < 1e-6 and same["translation_err_mm"] < 1e-6
    back = compare_labels(frames, _with_motion(frames, -1.0))     # every motion the other way
    assert back["yaw_gain"] == pytest.approx(-1.0, abs=0.01) and back["yaw_sign_agreement"] == 0.0
    assert back["translation_gain"] == pytest.approx(-1.0, abs=0.01)
    assert back["yaw_err_deg"] == pytest.approx(2 * same["yaw_reference_deg"], rel=0.01)
    keep = frames.video != 1                                      # the other set lacks one video
    part = compare_labels(frames, frames.subset(keep))
    assert part["frames_common"] == keep.sum() < len(frames) and part["frames_other"] == keep.sum()
    tw = frame_twists(frames)                                     # what the other leaves out: video 1's frames
    speed = np.linalg.norm(tw["translation_mm"], axis=1)
    assert part["missing_frames"] == (~keep).sum() and same["missing_frames"] == 0
    assert part["missing_turning_frames"] == (np.abs(tw["yaw_deg"][~keep]) > YAWING_DEG).sum() > 0
    assert part["speed_missing_mm"] == pytest.approx(speed[~keep].mean())
    assert speed[~keep].mean() != pytest.approx(speed[keep].mean(), rel=0.05)   # the two subsets differ
    assert part["speed_reference_mm"] == pytest.approx(speed[keep].mean())
    assert part["yaw_missing_deg"] == pytest.approx(np.abs(tw["yaw_deg"][~keep]).mean())
    assert np.isnan(same["speed_missing_mm"]) and np.isnan(same["yaw_missing_deg"])
    # a world's up tilted off the optical axis, and another set whose motion lacks its part along up: no lift,
    # the same carry
    up = np.array([0.0, -0.6, 0.8])
    tilted = dataclasses.replace(frames, up=np.tile(up, (len(frames), 1)))
    field = tilted.field.copy()
    field[:, 1:] -= np.einsum("nchw,c->nhw", field[:, 1:], up)[:, None] * up[None, :, None, None]
    flat = compare_labels(tilted, dataclasses.replace(tilted, field=field))
    assert flat["translation_gain_vertical"] == pytest.approx(0.0, abs=1e-6)
    assert flat["translation_gain_horizontal"] == pytest.approx(1.0) and 0 < flat["translation_gain"] < 1
    itself = compare_labels(tilted, tilted)
    assert itself["translation_gain_vertical"] == pytest.approx(1.0) == itself["translation_gain_horizontal"]
    assert np.isnan(same["translation_gain_vertical"])            # the videos' up: motion in the image plane only
    other = dataclasses.replace(frames, names=["x", "y", "z"])
    with pytest.raises(ValueError, match="share no frame"):
        compare_labels(frames, other)


def test_compare_labels_on_given_frames(frames2):
    """``frames=`` restricts the comparison to those reference frames: with a label set that halves the turn on
    video 1 only, the gain is 0.5 on video 1's frames and 1 on the rest; nothing outside counts as missing."""
    fs = frames2
    half = fs.field.copy()
    on1 = fs.video == 1
    half[on1, 1:] *= 0.5
    other = dataclasses.replace(fs, field=half)
    keys = [(fs.names[v], int(f)) for v, f in zip(fs.video, fs.frame)]
    whole = compare_labels(fs, other)
    inside = compare_labels(fs, other, {k for k, o in zip(keys, on1) if o})
    outside = compare_labels(fs, other, {k for k, o in zip(keys, on1) if not o})
    assert inside["frames_reference"] == on1.sum() and outside["frames_reference"] == (~on1).sum()
    assert inside["yaw_gain"] == pytest.approx(0.5, abs=0.02) and outside["yaw_gain"] == pytest.approx(1.0)
    assert 0.55 < whole["yaw_gain"] < 0.95
    assert inside["missing_frames"] == outside["missing_frames"] == 0
    with pytest.raises(ValueError, match="no reference frame"):
        compare_labels(fs, other, {("nope", 0)})


def test_span_keeps_that_part_of_each_demo(frames):
    """Each video has 6 labeled frames (given out of order here): ``0:0.5`` keeps its first 3, ``0.5:1`` the last
    3, in every video; the two spans partition the frames."""
    order = np.random.default_rng(0).permutation(len(frames))
    fs = frames.subset(order)
    first, rest = span_mask(fs, (0.0, 0.5)), span_mask(fs, (0.5, 1.0))
    assert not (first & rest).any() and (first | rest).all()
    for v in range(3):
        on = fs.video == v
        assert sorted(fs.frame[on & first]) == sorted(fs.frame[on])[:3]
    assert span_mask(fs, (0.0, 2.0)).all() and span_mask(fs, (0.9, 1.0)).sum() == 3      # each video's last frame
    for bad in ((0.5, 0.5), (1.0, 2.0), (-0.1, 0.5)):
        with pytest.raises(ValueError, match="0 <= A < B and A < 1"):
            span_mask(fs, bad)


def test_labels_command(tmp_path, capsys):
    ref = fake.write_dataset(tmp_path / "a", labeler="oracle", videos=2, frames=6)
    other = fake.write_dataset(tmp_path / "b", labeler="estimator", videos=2, frames=6)
    out = tmp_path / "cmp.json"
    assert main(["labels", str(ref), str(other), "policy.horizon=2", "--json", str(out)]) == 0
    figures = json.loads(out.read_text())
    assert figures["yaw_gain"] == pytest.approx(1.0) and figures["frames_common"] == 12 == figures["frames_other"]
    assert "\nyaw_gain: 1\n" in capsys.readouterr().out
    short = fake.write_dataset(tmp_path / "c", labeler="direct", videos=1, frames=6)   # labels one video of two
    within, without = tmp_path / "within.json", tmp_path / "without.json"
    assert main(["labels", str(ref), str(other), "--within", str(short), "policy.horizon=2", "--json", str(within)]) == 0
    assert main(["labels", str(ref), str(other), "--without", str(short), "policy.horizon=2", "--json",
                 str(without)]) == 0
    fw, fo = json.loads(within.read_text()), json.loads(without.read_text())
    assert fw["frames_reference"] == fo["frames_reference"] == 6 and fw["frames_common"] == 6
    half = tmp_path / "half.json"
    assert main(["labels", str(ref), str(other), "--span", "0:0.5", "--within", str(short), "policy.horizon=2",
                 "--json", str(half)]) == 0
    assert json.loads(half.read_text())["frames_reference"] == 3       # the first half of the one shared video
    capsys.readouterr()
    for bad, says in ((["labels", str(ref), str(tmp_path / "missing")], "missing"),
                      (["labels", str(ref), str(other), "policy.no_such_key=1"], "no_such_key"),
                      (["labels", str(ref), str(other), "--json", str(tmp_path / "a")], "is a folder")):
        assert main(bad) == 1
        err = capsys.readouterr().err
        assert says in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert ref.is_dir() and any(ref.iterdir())                     # the folder named by --json is untouched
    for span in ("0.5:0.2", "1:2", "half"):                         # refused as the arguments are read
        with pytest.raises(SystemExit):
            main(["labels", str(ref), str(other), "--span", span])
        assert "expected A:B, two fractions of each demo with 0 <= A < B and A < 1" in capsys.readouterr().err
