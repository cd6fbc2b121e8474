"""Trackers: sub-pixel accuracy, forward-backward / photometric rejection, optional backends' clear errors."""
from __future__ import annotations

import sys
import types

import numpy as np
import pytest

from motionfield.config import ConfigError
from motionfield.label.optional import MissingBackendError
from motionfield.label.trackers import TRACKERS, CoTrackerConfig, LKConfig, Tracker, TrackerConfig, build_tracker
from tests.label.synth import shift_image, texture, to_u8

SHIFT = np.array([1.3, -0.6])


def grid_points(h: int, w: int, border: int, step: int) -> np.ndarray:
    vs, us = np.mgrid[border:h - border:step, border:w - border:step]
    return np.stack([us.ravel(), vs.ravel()], axis=1).astype(np.float32)


@pytest.fixture(scope="module")
def translated_pair() -> np.ndarray:
    img = texture(96, 128, np.random.default_rng(0))
    return np.stack([to_u8(img), to_u8(shift_image(img, *SHIFT))])


@pytest.mark.parametrize("name", ["lk", "dis"])
def test_recovers_subpixel_translation(translated_pair, name):
    tracker = build_tracker(TrackerConfig(name=name))
    pts = grid_points(96, 128, 16, 4)
    tr = tracker.track(translated_pair, pts)
    assert tr.valid.mean() > 0.98
    err = np.linalg.norm(tr.points1 - pts - SHIFT, axis=1)[tr.valid]
    assert err.max() < 0.3, (name, np.percentile(err, [50, 90, 100]))
    np.testing.assert_array_equal(tr.points0, pts)


@pytest.mark.parametrize("name", ["lk", "dis"])
def test_rejects_occluded_points(name):
    rng = np.random.default_rng(1)
    h, w = 192, 256
    img, occluder = texture(h, w, rng), texture(h, w, rng, tint=(0.9, 0.5, 0.3))
    moved = shift_image(img, *SHIFT)
    moved[60:110, 120:180] = occluder[60:110, 120:180]  # something new covers this region in frame 1
    frames = np.stack([to_u8(img), to_u8(moved)])
    pts = grid_points(h, w, 8, 4)
    u, v = pts[:, 0], pts[:, 1]
    occluded = (u >= 124) & (u < 176) & (v >= 64) & (v < 106)
    far = ~((u >= 100) & (u < 200) & (v >= 40) & (v < 130))
    tr = build_tracker(TrackerConfig(name=name)).track(frames, pts)
    assert 1 - tr.valid[occluded].mean() > 0.95
    assert tr.valid[far].mean() > 0.9


def test_forward_backward_check_alone_catches_lk_occlusion():
    rng = np.random.default_rng(2)
    img, occluder = texture(96, 128, rng), texture(96, 128, rng, tint=(0.9, 0.5, 0.3))
    moved = shift_image(img, *SHIFT)
    moved[30:70, 60:110] = occluder[30:70, 60:110]
    pts = grid_points(96, 128, 8, 3)
    occluded = (pts[:, 0] >= 66) & (pts[:, 0] < 104) & (pts[:, 1] >= 36) & (pts[:, 1] < 64)
    tr = build_tracker(TrackerConfig(name="lk", max_patch_error=0.0)).track(
        np.stack([to_u8(img), to_u8(moved)]), pts)
    assert 1 - tr.valid[occluded].mean() > 0.95
    assert np.all(tr.fb_error[occluded & ~tr.valid] > 1.0)


def test_points_leaving_the_image_are_invalid(translated_pair):
    pts = np.array([[127.0, 50.0], [50.0, 0.0], [60.0, 40.0]], np.float32)
    tr = build_tracker(TrackerConfig(name="lk", fb_threshold_px=0.0)).track(translated_pair, pts)
    assert tr.valid.tolist() == [False, False, True]


def test_empty_points_and_bad_frames(translated_pair):
    tracker = build_tracker(TrackerConfig())
    tr = tracker.track(translated_pair, np.zeros((0, 2)))
    assert len(tr) == 0 and tr.points1.shape == (0, 2)
    with pytest.raises(ValueError, match="S,H,W,3 uint8"):
        tracker.track(translated_pair[:1], np.zeros((1, 2)))


def test_unknown_tracker_fails_in_one_line():
    with pytest.raises(ConfigError, match=r"tracker.name='raft': must be one of \['cotracker', 'dis', 'lk'\]"):
        TrackerConfig(name="raft")


def test_cotracker_without_package_or_checkpoint(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "cotracker", None)  # import fails as if not installed
    with pytest.raises(MissingBackendError, match="tracker 'cotracker': cannot import 'cotracker.predictor'.*pip"):
        build_tracker(TrackerConfig(name="cotracker"))
    _install_fake_cotracker(monkeypatch)
    with pytest.raises(MissingBackendError, match="no checkpoint given; set tracker.cotracker.checkpoint"):
        build_tracker(TrackerConfig(name="cotracker"))
    with pytest.raises(MissingBackendError, match="nothing.pth not found"):
        build_tracker(TrackerConfig(name="cotracker",
                                    cotracker=CoTrackerConfig(checkpoint=str(tmp_path / "nothing.pth"))))


def _install_fake_cotracker(monkeypatch) -> None:
    """A stand-in with CoTrackerPredictor's interface: moves every query by SHIFT, hides queries with u > 100."""
    import torch

    class FakePredictor(torch.nn.Module):
        def __init__(self, checkpoint, offline, window_len):
            super().__init__()
            assert offline and window_len == 60 and checkpoint.endswith("ckpt.pth")

        def forward(self, video, queries):
            b, s = video.shape[:2]
            assert video.shape[2] == 3 and queries.shape[-1] == 3 and (queries[..., 0] == 0).all()
            uv = queries[..., 1:]
            # forward clips move points by +SHIFT, reversed clips (first frame darker in this test) by -SHIFT
            sign = 1.0 if video[0, 0].mean() < video[0, -1].mean() else -1.0
            tracks = torch.stack([uv + sign * torch.tensor(SHIFT, dtype=uv.dtype) * k / (s - 1) for k in range(s)], 1)
            vis = (uv[..., 0] <= 100)[:, None].expand(b, s, -1)
            return tracks, vis

    pkg = types.ModuleType("cotracker")
    mod = types.ModuleType("cotracker.predictor")
    mod.CoTrackerPredictor = FakePredictor
    pkg.predictor = mod
    monkeypatch.setitem(sys.modules, "cotracker", pkg)
    monkeypatch.setitem(sys.modules, "cotracker.predictor", mod)


def test_cotracker_glue_with_a_stand_in_model(tmp_path, monkeypatch):
    _install_fake_cotracker(monkeypatch)
    (tmp_path / "ckpt.pth").write_bytes(b"")
    tracker = build_tracker(TrackerConfig(name="cotracker", max_patch_error=0.0,
                                          cotracker=CoTrackerConfig(checkpoint=str(tmp_path / "ckpt.pth"))))
    frames = np.stack([np.full((40, 120, 3), 10 * k, np.uint8) for k in range(3)])
    pts = np.array([[20.0, 10.0], [110.0, 20.0]], np.float32)
    tr = tracker.track(frames, pts)
    np.testing.assert_allclose(tr.points1, pts + SHIFT, atol=1e-6)
    assert tr.valid.tolist() == [True, False]
    np.testing.assert_allclose(tr.fb_error[0], 0.0, atol=1e-5)


def test_every_registered_tracker_is_a_tracker():
    assert TRACKERS.names() == ["cotracker", "dis", "lk"]
    assert all(issubclass(TRACKERS.get(n), Tracker) for n in TRACKERS.names())


def test_patch_error_takes_more_points_than_one_remap_call():
    """Dense tracks at 640x480 exceed cv2.remap's SHRT_MAX rows."""
    from motionfield.label.trackers import patch_error

    rng = np.random.default_rng(0)
    a = rng.integers(0, 255, (60, 80, 3), dtype=np.uint8)
    p = rng.uniform(0, 70, (40000, 2))
    e = patch_error(a, np.roll(a, 1, axis=1), p, p)
    assert e.shape == (40000,) and (e[:5] == patch_error(a, np.roll(a, 1, axis=1), p[:5], p[:5])).all()
    assert patch_error(a, a, p, p).max() == 0.0


def _object_on_background(shift=(2.4, -1.1), h=96, w=128, seed=5):
    """A textured disc moved by ``shift`` over a textured static background -> frames (2,H,W,3), masks (2,H,W),
    the disc's centre and radius."""
    rng = np.random.default_rng(seed)
    bg, obj = texture(h, w, rng), texture(h, w, rng, tint=(0.9, 0.6, 0.4))
    vs, us = np.mgrid[0:h, 0:w]
    c, r = np.array([60.0, 48.0]), 20.0
    masks = np.stack([(us - c[0] - d[0]) ** 2 + (vs - c[1] - d[1]) ** 2 <= r * r for d in ((0.0, 0.0), shift)])
    f1 = np.where(masks[1][..., None], shift_image(obj, *shift), bg)
    frames = np.stack([to_u8(np.where(masks[0][..., None], obj, bg)), to_u8(f1)])
    return frames, masks, c, r


def test_filled_background_removes_the_outline_bias_of_a_window_tracker():
    """At the outline LK's window averages the object's motion with the static background's; with the background
    filled (the masks given) the outline points move as the object does."""
    shift = np.array([2.4, -1.1])
    frames, masks, c, r = _object_on_background(tuple(shift))
    pts = grid_points(96, 128, 4, 1)
    pts = pts[masks[0][pts[:, 1].astype(int), pts[:, 0].astype(int)]]
    outline = np.linalg.norm(pts - c, axis=1) > r - 3
    err = {}
    for bg in ("keep", "mean", "inpaint"):
        tr = build_tracker(TrackerConfig(name="lk", background=bg, lk=LKConfig(win_size=9))).track(frames, pts, masks)
        ok = tr.valid & outline
        assert ok.sum() > 50, bg
        err[bg] = np.linalg.norm(tr.points1[ok] - pts[ok] - shift, axis=1).mean()
    assert err["mean"] < 0.6 * err["keep"] and err["inpaint"] < 0.6 * err["keep"], err
    # without masks, or with `keep`, the frames are tracked as given
    a = build_tracker(TrackerConfig(name="lk", background="mean")).track(frames, pts)
    b = build_tracker(TrackerConfig(name="lk")).track(frames, pts, masks)
    np.testing.assert_array_equal(a.points1, b.points1)


def test_fill_background_modes_and_bad_masks():
    from motionfield.label.trackers import fill_background

    frames, masks, _, _ = _object_on_background()
    masks = masks.copy()
    masks[1] = False                          # an empty mask keeps its frame
    out = fill_background(frames, masks, "mean")
    np.testing.assert_array_equal(out[1], frames[1])
    np.testing.assert_array_equal(out[0][masks[0]], frames[0][masks[0]])
    assert (out[0][~masks[0]] == frames[0][masks[0]].mean(axis=0).round().astype(np.uint8)).all()
    assert fill_background(frames, masks, "keep") is frames
    with pytest.raises(ValueError, match="masks must be"):
        build_tracker(TrackerConfig(background="mean")).track(frames, grid_points(96, 128, 8, 8), masks[:, :10])
    with pytest.raises(ConfigError, match="tracker.background"):
        TrackerConfig(background="blur")
