"""Label and policy diagnostics (``python -m motionfield.policy.diagnostics``) on the synthetic videos, whose
square turns 0.05 rad about the camera's optical axis (their T_bc is the identity: the world's vertical) and
slides towards the target at every frame."""
import dataclasses
import json

import numpy as np
import pytest

from motionfield.policy.config import PolicyConfig
from motionfield.policy.data import build_frameset
from motionfield.policy.diagnostics import compare_labels, frame_twists, main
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
    empty = dataclasses.replace(frames, valid=np.zeros_like(frames.valid))
    tw0 = frame_twists(empty)
    assert not tw0["yaw_deg"].any() and not tw0["translation_mm"].any()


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
    part = compare_labels(frames, dataclasses.replace(
        frames, **{k: getattr(frames, k)[keep] for k in ("rgb", "depth", "mask_object", "mask_target", "field",
                                                         "valid", "K", "up", "box", "video", "frame")}))
    assert part["frames_common"] == keep.sum() < len(frames) and part["frames_other"] == keep.sum()
    other = dataclasses.replace(frames, names=["x", "y", "z"])
    with pytest.raises(ValueError, match="share no frame"):
        compare_labels(frames, other)


def test_labels_command(tmp_path, capsys):
    ref = fake.write_dataset(tmp_path / "a", labeler="oracle", videos=2, frames=6)
    other = fake.write_dataset(tmp_path / "b", labeler="estimator", videos=2, frames=6)
    out = tmp_path / "cmp.json"
    assert main(["labels", str(ref), str(other), "policy.horizon=2", "--json", str(out)]) == 0
    figures = json.loads(out.read_text())
    assert figures["yaw_gain"] == pytest.approx(1.0) and figures["frames_common"] == 12 == figures["frames_other"]
    assert "\nyaw_gain: 1\n" in capsys.readouterr().out
    assert main(["labels", str(ref), str(tmp_path / "missing")]) == 1
    assert "missing" in capsys.readouterr().err
