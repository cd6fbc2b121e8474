"""Project-format round trip, the authors' format end to end, and the dispatcher."""
from __future__ import annotations

import hashlib

import numpy as np
import pytest

from motionfield.geometry import make_K
from motionfield.video import Video, find_videos, load_video, read_authors_video, read_video, write_video
from motionfield.video.rgbio import write_rgb_mp4
from tests.label.synth import disc_video


def make_video(num_frames: int = 6, h: int = 48, w: int = 64, seed: int = 0) -> Video:
    rng = np.random.default_rng(seed)
    rgb, masks = disc_video(num_frames, h, w, radius=10.0, seed=seed)
    depth = rng.uniform(0.3, 0.8, (num_frames, h, w)).astype(np.float32)
    depth[:, :3, :5] = 0.0
    poses = np.tile(np.eye(4), (num_frames, 1, 1))
    poses[:, :3, 3] = rng.normal(size=(num_frames, 3))
    return Video(rgb=rgb, depth=depth, K=make_K(55.5, 56.25, 31.5, 23.75), fps=15.0, name="clip",
                 masks={"object": masks, "target": ~masks}, boxes=np.array([[3.0, 4.5, 20.0, 30.0]]),
                 poses={"object": poses}, depth_clean=depth + 0.001, T_bc=np.diag([1.0, -1.0, -1.0, 1.0]),
                 meta={"task": "rotate", "seed": 3})


def assert_same_except_rgb(a: Video, b: Video) -> None:
    np.testing.assert_allclose(b.depth, a.depth, atol=5e-4 + 1e-7)
    assert b.depth.dtype == np.float32 and np.all((b.depth == 0) == (a.depth == 0))
    np.testing.assert_array_equal(b.K, a.K)
    assert b.fps == a.fps and b.name == a.name and b.meta == a.meta
    assert sorted(b.masks) == sorted(a.masks)
    for k in a.masks:
        np.testing.assert_array_equal(b.masks[k], a.masks[k])
    np.testing.assert_array_equal(b.poses["object"], a.poses["object"])
    np.testing.assert_array_equal(b.depth_clean, a.depth_clean)
    np.testing.assert_array_equal(b.T_bc, a.T_bc)
    np.testing.assert_array_equal(b.boxes, a.boxes)


def test_round_trip_png_is_lossless(tmp_path):
    v = make_video()
    write_video(v, tmp_path / "clip", rgb_codec="png")
    r = read_video(tmp_path / "clip")
    np.testing.assert_array_equal(r.rgb, v.rgb)
    assert_same_except_rgb(v, r)


def test_round_trip_mp4_close_and_deterministic(tmp_path):
    v = make_video()
    write_video(v, tmp_path / "a")
    write_video(v, tmp_path / "b")
    digest = [hashlib.sha256((tmp_path / x / "rgb.mp4").read_bytes()).hexdigest() for x in "ab"]
    assert digest[0] == digest[1]
    r = load_video(tmp_path / "a")
    assert r.rgb.shape == v.rgb.shape
    assert np.abs(r.rgb.astype(int) - v.rgb.astype(int)).mean() < 5.0  # worst case: fine colour noise
    assert_same_except_rgb(v, r)


def test_minimal_video_round_trip_and_overwrite(tmp_path):
    v = make_video()
    bare = Video(rgb=v.rgb, depth=v.depth, K=v.K, fps=v.fps, name="bare")
    write_video(v, tmp_path / "x", rgb_codec="png")
    write_video(bare, tmp_path / "x", rgb_codec="png")  # replaces the whole folder
    r = read_video(tmp_path / "x")
    assert r.masks == {} and r.poses == {} and r.depth_clean is None and r.T_bc is None and r.boxes is None
    assert not (tmp_path / "x" / "masks.npz").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["x"]


def write_authors(folder, prefix: str = "clip03_", num_frames: int = 5, h: int = 48, w: int = 64,
                  with_bbox: bool = True, depth_mm=None):
    rgb, _ = disc_video(num_frames, h, w, radius=10.0)
    folder.mkdir(parents=True, exist_ok=True)
    write_rgb_mp4(folder / f"{prefix}rgb.mp4", rgb, fps=30.0, pix_fmt="yuv420p")
    if depth_mm is None:
        depth_mm = np.random.default_rng(1).integers(300, 900, (num_frames, h, w)).astype(np.uint16)
    np.savez_compressed(folder / f"{prefix}depth.npz", depth=depth_mm)
    np.savez_compressed(folder / f"{prefix}camera.npz", fx=np.array(60.0), fy=np.array(61.0), cx=np.array(31.5),
                        cy=np.array(23.5))
    if with_bbox:
        np.savez_compressed(folder / f"{prefix}bbox.npz", bbox=np.array([[10, 12, 30, 34], [40, 5, 60, 20]]))
    return rgb, depth_mm


def test_authors_format_end_to_end(tmp_path):
    rgb, depth_mm = write_authors(tmp_path)
    for ref in (tmp_path, tmp_path / "clip03_", tmp_path / "clip03", tmp_path / "clip03_rgb.mp4"):
        v = read_authors_video(ref)
        assert v.name == "clip03" and v.num_frames == 5 and v.hw == (48, 64) and v.fps == 30.0
        np.testing.assert_allclose(v.depth, depth_mm / 1000.0, rtol=1e-6)
        np.testing.assert_array_equal(v.K, [[60.0, 0, 31.5], [0, 61.0, 23.5], [0, 0, 1]])
        np.testing.assert_array_equal(v.boxes, [[10, 12, 30, 34], [40, 5, 60, 20]])
        assert np.abs(v.rgb.astype(int) - rgb.astype(int)).mean() < 8.0  # the authors' files: 4:2:0
    assert load_video(tmp_path).name == "clip03"


def test_authors_format_without_bbox(tmp_path):
    write_authors(tmp_path, with_bbox=False)
    assert read_authors_video(tmp_path).boxes is None


def test_find_videos_lists_both_formats(tmp_path):
    write_video(make_video(), tmp_path / "proj", rgb_codec="png")
    write_authors(tmp_path, prefix="a_")
    write_authors(tmp_path, prefix="b_")
    found = find_videos(tmp_path)
    assert [p.name for p in found] == ["proj", "a_", "b_"]
    assert [load_video(p).name for p in found] == ["clip", "a", "b"]


def test_load_video_rejects_an_unknown_path(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a video"):
        load_video(tmp_path / "nothing")
