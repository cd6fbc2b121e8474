"""Bad input: one clear VideoFormatError naming the file, and no partial output."""
from __future__ import annotations

import json

import numpy as np
import pytest

import motionfield.video.io as vio
from motionfield.video import Video, VideoFileMissingError, VideoFormatError, load_video, read_authors_video, \
    read_video, write_video
from tests.video.test_io import make_video, write_authors


def _authors_error(tmp_path, match: str, file: str, **kw) -> VideoFormatError:
    with pytest.raises(VideoFormatError, match=match) as exc:
        read_authors_video(tmp_path / "clip03_")
    assert file in str(exc.value), str(exc.value)
    return exc.value


def test_missing_depth_file(tmp_path):
    write_authors(tmp_path)
    (tmp_path / "clip03_depth.npz").unlink()
    err = _authors_error(tmp_path, "not found", "clip03_depth.npz")
    assert isinstance(err, FileNotFoundError)


def test_missing_camera_file(tmp_path):
    write_authors(tmp_path)
    (tmp_path / "clip03_camera.npz").unlink()
    _authors_error(tmp_path, "camera intrinsics file not found", "clip03_camera.npz")


def test_missing_rgb_file(tmp_path):
    write_authors(tmp_path)
    (tmp_path / "clip03_rgb.mp4").unlink()
    with pytest.raises(VideoFileMissingError, match="clip03_rgb.mp4"):
        read_authors_video(tmp_path / "clip03_")


def test_corrupt_depth_file(tmp_path):
    write_authors(tmp_path)
    (tmp_path / "clip03_depth.npz").write_bytes(b"PK\x03\x04 definitely not a zip archive")
    _authors_error(tmp_path, "corrupt depth file", "clip03_depth.npz")


def test_corrupt_rgb_file(tmp_path):
    write_authors(tmp_path)
    (tmp_path / "clip03_rgb.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42 garbage" * 10)
    _authors_error(tmp_path, "cannot decode rgb video", "clip03_rgb.mp4")


def test_depth_in_metres_is_not_millimetres(tmp_path):
    depth_m = np.random.default_rng(0).uniform(0.3, 0.9, (5, 48, 64)).astype(np.float32)
    write_authors(tmp_path, depth_mm=depth_m)
    _authors_error(tmp_path, "not millimetres.*looks like metres", "clip03_depth.npz")


def test_depth_too_large_for_millimetres(tmp_path):
    write_authors(tmp_path, depth_mm=np.full((5, 48, 64), 5e5, np.float32))
    _authors_error(tmp_path, "not millimetres", "clip03_depth.npz")


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_nan_inf_depth(tmp_path, bad):
    d = np.full((5, 48, 64), 500.0, np.float32)
    d[2, 3, 4] = bad
    write_authors(tmp_path, depth_mm=d)
    _authors_error(tmp_path, "1 NaN/inf", "clip03_depth.npz")


def test_negative_depth(tmp_path):
    d = np.full((5, 48, 64), 500.0, np.float32)
    d[0, 0, 0] = -1
    write_authors(tmp_path, depth_mm=d)
    _authors_error(tmp_path, "negative", "clip03_depth.npz")


def test_frame_count_mismatch(tmp_path):
    write_authors(tmp_path, depth_mm=np.full((4, 48, 64), 500, np.uint16))
    _authors_error(tmp_path, "frame-count mismatch: depth has 4 frames, rgb clip03_rgb.mp4 has 5", "clip03_depth.npz")


def test_frame_size_mismatch(tmp_path):
    write_authors(tmp_path, depth_mm=np.full((5, 24, 32), 500, np.uint16))
    _authors_error(tmp_path, "depth frames are 24x32", "clip03_depth.npz")


def test_missing_intrinsics(tmp_path):
    write_authors(tmp_path)
    np.savez_compressed(tmp_path / "clip03_camera.npz", fx=60.0, cx=31.5, cy=23.5)
    _authors_error(tmp_path, r"missing intrinsics \['fy'\]", "clip03_camera.npz")


def test_bad_boxes(tmp_path):
    write_authors(tmp_path)
    np.savez_compressed(tmp_path / "clip03_bbox.npz", bbox=np.array([[10, 12, 5, 34]]))
    _authors_error(tmp_path, "x1 > x0", "clip03_bbox.npz")


def test_project_missing_camera_keys(tmp_path):
    write_video(make_video(), tmp_path / "v", rgb_codec="png")
    cam = json.loads((tmp_path / "v" / "camera.json").read_text())
    del cam["cx"]
    (tmp_path / "v" / "camera.json").write_text(json.dumps(cam))
    with pytest.raises(VideoFormatError, match=r"camera.json: missing intrinsics \['cx'\]"):
        read_video(tmp_path / "v")


def test_project_missing_png_frame_and_meta(tmp_path):
    write_video(make_video(), tmp_path / "v", rgb_codec="png")
    (tmp_path / "v" / "rgb" / "000003.png").unlink()
    with pytest.raises(VideoFileMissingError, match="000003.png"):
        read_video(tmp_path / "v")
    (tmp_path / "v" / "meta.json").unlink()
    with pytest.raises(VideoFileMissingError, match="not a video"):
        load_video(tmp_path / "v")


def test_project_depth_replaced_by_metres(tmp_path):
    v = make_video()
    write_video(v, tmp_path / "v", rgb_codec="png")
    np.savez_compressed(tmp_path / "v" / "depth.npz", depth=v.depth)
    with pytest.raises(VideoFormatError, match="depth.npz: depth is not millimetres"):
        read_video(tmp_path / "v")


def test_write_rejects_millimetres_and_nan_without_output(tmp_path):
    v = make_video()
    with pytest.raises(VideoFormatError, match="looks like millimetres"):
        write_video(Video(rgb=v.rgb, depth=v.depth * 1000, K=v.K, fps=v.fps), tmp_path / "v")
    bad = v.depth.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(VideoFormatError, match="NaN/inf"):
        write_video(Video(rgb=v.rgb, depth=bad, K=v.K, fps=v.fps), tmp_path / "v")
    assert list(tmp_path.iterdir()) == []


def test_failure_mid_write_leaves_previous_folder(tmp_path, monkeypatch):
    v = make_video()
    write_video(v, tmp_path / "v", rgb_codec="png")
    before = sorted(p.name for p in (tmp_path / "v").iterdir())
    real = vio.save_npz

    def failing(path, **arrays):
        if path.name == "masks.npz":
            raise OSError("disk full")
        return real(path, **arrays)

    monkeypatch.setattr(vio, "save_npz", failing)
    with pytest.raises(OSError, match="disk full"):
        write_video(make_video(seed=1), tmp_path / "v", rgb_codec="png")
    assert [p.name for p in tmp_path.iterdir()] == ["v"]  # no temporary left behind
    assert sorted(p.name for p in (tmp_path / "v").iterdir()) == before
    np.testing.assert_array_equal(read_video(tmp_path / "v").rgb, v.rgb)
