"""The ``label`` stage end to end on tiny synthetic videos (authors' format and the project format)."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from motionfield.label.dataset import open_labels
from motionfield.label.sampling import erode_mask
from motionfield.label.pipeline import frame_pairs, merge_parts, run
from motionfield.stage import run_stage
from motionfield.video.rgbio import write_rgb_mp4
from tests.label.synth import disc_video

F = 100.0
Z_OBJ, Z_BG = 0.5, 0.7
STEP = (2.0, 1.0)  # pixels per frame


def write_authors_clip(folder: Path, prefix: str = "clip01_", num_frames: int = 6, h: int = 96, w: int = 128,
                       seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A textured disc translating fronto-parallel at 0.5 m over a textured wall at 0.7 m, authors' files.

    Returns the true masks (T,H,W) and the true per-frame 3D motion (3,) in metres."""
    rgb, masks = disc_video(num_frames, h, w, radius=18.0, seed=seed, step=STEP)
    depth = np.where(masks, Z_OBJ, Z_BG)
    folder.mkdir(parents=True, exist_ok=True)
    write_rgb_mp4(folder / f"{prefix}rgb.mp4", rgb, fps=30.0, pix_fmt="yuv420p")
    np.savez_compressed(folder / f"{prefix}depth.npz", depth=np.rint(depth * 1000).astype(np.uint16))
    np.savez_compressed(folder / f"{prefix}camera.npz", fx=np.array(F), fy=np.array(F), cx=np.array((w - 1) / 2),
                        cy=np.array((h - 1) / 2))
    vs, us = np.nonzero(masks[0])
    np.savez_compressed(folder / f"{prefix}bbox.npz", bbox=np.array([[us.min(), vs.min(), us.max() + 1, vs.max() + 1]]))
    return masks, np.array([STEP[0] * Z_OBJ / F, STEP[1] * Z_OBJ / F, 0.0])


def test_frame_pairs_respect_stride_step_and_empty_masks():
    m = np.ones((7, 4, 4), bool)
    m[2] = False
    assert frame_pairs(m, 2, 1, 0, 3) == ([0, 1, 3, 4], 1)
    assert frame_pairs(m, 1, 2, 2, 3) == ([0, 4], 1)


def test_label_stage_end_to_end_on_authors_format(tmp_path):
    vids = tmp_path / "my_videos"
    masks, motion = write_authors_clip(vids)
    metrics = run_stage("label", run, [f"label.videos={vids}", "label.task=demo", "label.labeler.name=direct",
                                       "label.segmenter.name=grabcut", "label.tracker.name=lk", "label.max_frames=0"],
                        preset="smoke", root=tmp_path)
    man, videos = open_labels(tmp_path / "data/labels/demo/direct")
    assert man["videos"] == ["clip01"] and man["frames"] == 5 and man["segmenter"] == "grabcut"
    assert metrics["frames_labeled"] == 5 and metrics["videos"] == 1 and metrics["frames_per_s"] > 0
    lv = videos[0]
    assert lv.field.shape == (5, 4, 96, 128) and lv.frame.tolist() == [0, 1, 2, 3, 4]
    assert np.isnan(lv.T_gt).all()  # no ground truth in the authors' format
    iou = [(lv.mask_object[i] & masks[i]).sum() / (lv.mask_object[i] | masks[i]).sum() for i in range(5)]
    assert min(iou) > 0.8
    for i in range(5):
        assert (lv.valid[i] & masks[i]).sum() > 300
        v = lv.valid[i] & erode_mask(masks[i], 8)  # LK windows inside the disc (edge windows see the wall)
        med = np.median(lv.field[i, 1:, v], axis=0)
        np.testing.assert_allclose(med, motion, atol=1.5e-3)
        np.testing.assert_allclose(np.median(lv.field[i, 0, v]), Z_OBJ, atol=2e-3)


def test_sharded_label_runs_merge_into_one_dataset(tmp_path):
    vids = tmp_path / "vids"
    for k in range(3):
        write_authors_clip(vids, prefix=f"clip{k}_", num_frames=3, h=64, w=80, seed=k)
    common = [f"label.videos={vids}", "label.task=t", "label.labeler.name=direct", "label.segmenter.name=grabcut",
              "label.overlay.videos=0", "label.num_shards=2"]
    parts = []
    for s in range(2):
        root = tmp_path / f"job{s}"
        run_stage("label", run, [*common, f"label.shard={s}"], preset="smoke", root=root)
        parts.append(root / "data/labels/t/direct")
        assert not (parts[-1] / "manifest.json").exists()
    man = merge_parts(parts, tmp_path / "merged")
    assert man["videos"] == ["clip0", "clip1", "clip2"] and man["frames"] == 6
    _, videos = open_labels(tmp_path / "merged")
    assert [len(v) for v in videos] == [2, 2, 2]
    with pytest.raises(ValueError, match="parts \\[1\\] of 2 missing"):
        merge_parts(parts[:1], tmp_path / "bad")
    assert json.loads((tmp_path / "merged/manifest.json").read_text())["labeler"] == "direct"


def test_label_stage_fails_cleanly_without_videos(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="no videos"):
        run_stage("label", run, [f"label.videos={tmp_path / 'empty'}"], preset="smoke", root=tmp_path)
    assert not (tmp_path / "data/labels").exists() or not any((tmp_path / "data/labels").rglob("manifest.json"))


def test_label_stage_gives_the_tracker_each_frames_mask(tmp_path, monkeypatch):
    """With ``label.tracker.background`` the stage hands the tracker the object masks of the pair's frames, and
    the manifest records the setting."""
    from motionfield.label.trackers import Tracker

    seen = []
    track = Tracker.track

    def spy(self, frames, points0, masks=None):
        seen.append((np.asarray(frames).shape, None if masks is None else np.asarray(masks).copy()))
        return track(self, frames, points0, masks)

    monkeypatch.setattr(Tracker, "track", spy)
    vids = tmp_path / "my_videos"
    write_authors_clip(vids, num_frames=4)
    run_stage("label", run, [f"label.videos={vids}", "label.task=demo", "label.labeler.name=direct",
                             "label.segmenter.name=grabcut", "label.tracker.name=lk", "label.max_frames=0",
                             "label.tracker.background=mean"], preset="smoke", root=tmp_path)
    man, videos = open_labels(tmp_path / "data/labels/demo/direct")
    assert man["tracker_background"] == "mean"
    pair_calls = [m for shape, m in seen if m is not None]
    assert len(pair_calls) == 3                  # one per labeled pair; grabcut's own warps pass no masks
    mo = videos[0].mask_object                   # the masks of the labeled frames 0, 1, 2
    for i, m in enumerate(pair_calls):
        assert m.shape == (2, 96, 128) and m[0].any()
        np.testing.assert_array_equal(m[0], mo[i])   # frame t's mask, then frame t + 1's
        if i + 1 < len(mo):
            np.testing.assert_array_equal(m[1], mo[i + 1])
