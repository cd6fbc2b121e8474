"""Segmenters: GrabCut propagation quality, first-frame boxes, the sim backend, SAM2's clear errors and glue."""
from __future__ import annotations

import sys
import types

import numpy as np
import pytest

from motionfield.config import ConfigError
from motionfield.label.optional import MissingBackendError
from motionfield.label.segmenters import SAM2Config, SegmenterConfig, build_segmenter, initial_boxes, mask_box
from motionfield.video import Video, read_video, write_video
from tests.label.synth import disc_video


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def test_grabcut_follows_a_textured_object_through_an_mp4_video(tmp_path):
    rgb, masks = disc_video(30, 120, 160, radius=20.0, step=(2.5, 1.0), bg_tint=(0.6, 0.6, 0.6),
                            obj_tint=(0.8, 0.6, 0.5))
    loose_box = mask_box(masks[0]) + np.array([-4.0, -3.0, 5.0, 4.0])  # a hand-drawn box, not tight
    video = Video(rgb=rgb, depth=np.full(rgb.shape[:3], 0.5, np.float32), K=np.eye(3), fps=15.0, boxes=loose_box[None])
    write_video(video, tmp_path / "v")  # lossy mp4 in between, as real data
    out = build_segmenter(SegmenterConfig(name="grabcut")).segment(read_video(tmp_path / "v"))
    assert list(out) == ["object"] and out["object"].shape == masks.shape and out["object"].dtype == bool
    ious = [iou(out["object"][k], masks[k]) for k in range(len(masks))]
    assert min(ious) >= 0.8, np.round(ious, 3)


def test_initial_boxes_names():
    rgb = np.zeros((2, 8, 8, 3), np.uint8)
    base = dict(rgb=rgb, depth=np.ones((2, 8, 8), np.float32), K=np.eye(3), fps=1.0)
    boxes = np.array([[0, 0, 4, 4], [1, 1, 5, 5], [2, 2, 6, 6]], float)
    assert list(initial_boxes(Video(**base, boxes=boxes))) == ["object", "target", "obj2"]
    named = Video(**base, boxes=boxes[:2], meta={"object_names": ["peg", "slot"]})
    assert list(initial_boxes(named)) == ["peg", "slot"]
    m = np.zeros((2, 8, 8), bool)
    m[0, 2:4, 3:7] = True
    from_masks = initial_boxes(Video(**base, masks={"object": m, "empty": np.zeros_like(m)}))
    assert list(from_masks) == ["object"]
    np.testing.assert_array_equal(from_masks["object"], [3, 2, 7, 4])
    with pytest.raises(ValueError, match="no first-frame boxes"):
        initial_boxes(Video(**base))


def test_sim_segmenter_returns_the_videos_masks():
    rgb, masks = disc_video(3, 32, 40, radius=6.0)
    video = Video(rgb=rgb, depth=np.ones(rgb.shape[:3], np.float32), K=np.eye(3), fps=1.0, masks={"object": masks})
    out = build_segmenter(SegmenterConfig(name="sim")).segment(video)
    np.testing.assert_array_equal(out["object"], masks)
    video.masks = {}
    with pytest.raises(ValueError, match="carries no masks; use segmenter.name=grabcut or sam2"):
        build_segmenter(SegmenterConfig()).segment(video)


def test_unknown_segmenter_fails_in_one_line():
    with pytest.raises(ConfigError, match=r"segmenter.name='sam': must be one of \['grabcut', 'sam2', 'sim'\]"):
        SegmenterConfig(name="sam")


def _install_fake_sam2(monkeypatch) -> list:
    """A stand-in with SAM2's video-predictor interface: the mask of each object is its prompt box."""
    import torch

    calls: list = []

    class FakePredictor:
        def init_state(self, video_path):
            import cv2
            from pathlib import Path

            frames = sorted(Path(video_path).glob("*.jpg"))
            calls.append(("init", len(frames)))
            h, w = cv2.imread(str(frames[0])).shape[:2]
            return {"n": len(frames), "hw": (h, w), "boxes": {}}

        def add_new_points_or_box(self, inference_state, frame_idx, obj_id, box):
            assert frame_idx == 0
            inference_state["boxes"][obj_id] = box

        def propagate_in_video(self, state):
            h, w = state["hw"]
            ids = sorted(state["boxes"])
            for f in range(state["n"]):
                logits = torch.full((len(ids), 1, h, w), -1.0)
                for j, i in enumerate(ids):
                    x0, y0, x1, y1 = (int(v) for v in state["boxes"][i])
                    logits[j, 0, y0:y1, x0 + f:x1 + f] = 1.0
                yield f, ids, logits

    def build_sam2_video_predictor(model_cfg, ckpt, device):
        calls.append(("build", model_cfg, device))
        return FakePredictor()

    pkg = types.ModuleType("sam2")
    mod = types.ModuleType("sam2.build_sam")
    mod.build_sam2_video_predictor = build_sam2_video_predictor
    pkg.build_sam = mod
    monkeypatch.setitem(sys.modules, "sam2", pkg)
    monkeypatch.setitem(sys.modules, "sam2.build_sam", mod)
    return calls


def test_sam2_without_package_or_checkpoint(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "sam2", None)
    with pytest.raises(MissingBackendError, match="segmenter 'sam2': cannot import 'sam2.build_sam'.*pip"):
        build_segmenter(SegmenterConfig(name="sam2"))
    _install_fake_sam2(monkeypatch)
    with pytest.raises(MissingBackendError, match="set segmenter.sam2.checkpoint"):
        build_segmenter(SegmenterConfig(name="sam2"))


def test_sam2_glue_with_a_stand_in_model(tmp_path, monkeypatch):
    calls = _install_fake_sam2(monkeypatch)
    (tmp_path / "sam.pt").write_bytes(b"")
    seg = build_segmenter(SegmenterConfig(name="sam2", sam2=SAM2Config(checkpoint=str(tmp_path / "sam.pt"),
                                                                      device="cpu")))
    rgb = np.zeros((3, 20, 30, 3), np.uint8)
    video = Video(rgb=rgb, depth=np.ones((3, 20, 30), np.float32), K=np.eye(3), fps=1.0,
                  boxes=np.array([[2, 3, 6, 8], [10, 10, 14, 12]], float))
    out = seg.segment(video)
    assert sorted(out) == ["object", "target"] and calls[0][0] == "build" and calls[1] == ("init", 3)
    assert out["object"][2, 3:8, 4:8].all() and out["object"][2].sum() == 20
    assert out["target"][0, 10:12, 10:14].all() and out["target"][0].sum() == 8
