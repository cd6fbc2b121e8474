"""The ``label`` stage on a simulated demo: GrabCut masks of a textured object against the simulator's masks."""
from __future__ import annotations

import copy

import numpy as np
import pytest

from motionfield.label.dataset import open_labels
from motionfield.label.pipeline import run
from motionfield.stage import run_stage
from motionfield.video import write_video
from motionfield.video.types import Video


def sim_demo(task: str = "track", frames: int = 10, width: int = 320, height: int = 240) -> Video:
    """A few frames of the hand demonstrating ``task`` (smoke world at ``width`` x ``height``)."""
    from motionfield.config import load
    from motionfield.sim.env import make_task

    cfg = copy.deepcopy(load(preset="smoke"))
    cfg.sim.camera.width, cfg.sim.camera.height = width, height
    cfg.sim.layout_yaw_deg = [-180.0, 180.0]   # the layout these figures were measured on (README, GrabCut)
    cfg.sim.tasks.track.start = "anywhere"      # ... with the pen's start of then (in view from the first frame)
    env = make_task(task, cfg.sim)
    obs = [env.reset(seed=0, agent="hand")]
    obs += [env.step_demo() for _ in range(frames - 1)]
    names = list(obs[0].masks)
    return Video(rgb=np.stack([o.rgb for o in obs]), depth=np.stack([o.depth for o in obs]), K=obs[0].K,
                 fps=float(cfg.sim.fps), name=f"{task}_demo", masks={n: np.stack([o.masks[n] for o in obs]) for n in names},
                 poses={n: np.stack([o.poses[n] for o in obs]) for n in obs[0].poses},
                 depth_clean=np.stack([o.depth_clean for o in obs]), T_bc=obs[0].T_bc)


@pytest.mark.slow
def test_grabcut_labels_a_simulated_demo_with_sim_quality_masks(tmp_path):
    v = sim_demo()
    write_video(v, tmp_path / "demos/track/ep0")
    metrics = run_stage("label", run, [f"label.videos={tmp_path / 'demos/track'}", "label.task=track",
                                       "label.segmenter.name=grabcut", "label.labeler.name=direct",
                                       "label.max_frames=0"], preset="smoke", root=tmp_path)
    _, (lv,) = open_labels(tmp_path / "data/labels/track/direct")
    gt = v.masks["object"][lv.frame]
    iou = (lv.mask_object & gt).sum(axis=(1, 2)) / (lv.mask_object | gt).sum(axis=(1, 2))
    assert iou.mean() >= 0.8 and iou.min() >= 0.75, np.round(iou, 3)  # issue 6: IoU >= 0.8 (mean over frames)
    assert len(lv) == v.num_frames - 1 and np.isfinite(lv.T_gt).all()
    assert metrics["epe_vs_gt_mm"] > 0 and metrics["mean_tracks_kept"] > 0
