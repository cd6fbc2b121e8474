"""The ``evaluate`` stage end to end on the smoke preset: a checkpoint policy and the ground-truth source."""
import json

import pytest
import torch

from motionfield.config import ConfigError, load
from motionfield.evaluation.pipeline import (MissingPolicyError, check_held_out, episode_seeds,
                                             evaluation_sim_config, run)
from motionfield.policy.config import model_dir
from motionfield.policy.data import Normalizer
from motionfield.policy.model import PolicyModel
from motionfield.policy.policy import CHECKPOINT_NAME, checkpoint_dict
from motionfield.sim.record import episode_seed
from motionfield.stage import run_stage
from motionfield.train_utils import save_checkpoint


def _fake_checkpoint(root, cfg, task, labeler="estimator", head="diffusion"):
    """A freshly initialised smoke-size policy saved in the train_policy layout (untrained: only the plumbing
    is under test)."""
    pc = cfg.policy
    pc.head = head
    torch.manual_seed(0)
    model = PolicyModel(pc, Normalizer(depth_offset_m=0.45, abs_depth_scale_m=0.05, depth_scale_m=0.01,
                                       motion_scale_m=0.003, f_ref=150.0))
    path = root / model_dir(pc.out_dir, task, labeler, head) / CHECKPOINT_NAME
    path.parent.mkdir(parents=True)
    meta = {"task": task, "labeler": labeler, "head": head, "variant": "full"}
    save_checkpoint(path, checkpoint_dict(model, model.state_dict(), {}, meta))


def _ov(task, method):
    return [f"evaluate.task={task}", f"evaluate.method={method}", "run.device=cpu"]


@pytest.mark.slow
def test_evaluate_stage_writes_metrics_for_a_checkpoint_policy(tmp_path):
    cfg = load(_ov("insert", "ours"), preset="smoke")
    _fake_checkpoint(tmp_path, cfg, "insert")
    metrics = run_stage("evaluate", run, overrides=_ov("insert", "ours"), preset="smoke", root=tmp_path)
    d = json.loads((tmp_path / "metrics" / "eval" / "insert" / "ours.json").read_text())
    assert d["task"] == "insert" and d["method"] == "ours" and d["episodes"] == 1
    assert d["seeds"] == episode_seeds(cfg) and len(d["seeds"]) == 1
    assert 0.0 <= d["success_ci95"][0] <= d["success_rate"] <= d["success_ci95"][1] <= 1.0
    ep = d["per_episode"][0]
    assert ep["steps"] == ep["step_limit"] >= cfg.evaluate.min_steps  # an untrained policy does not succeed
    assert d["control_rate_hz"] > 0 and d["path_deviation_mm"] >= 0
    assert metrics["success_rate"] == d["success_rate"]


@pytest.mark.slow
def test_evaluate_stage_ground_truth_source_and_missing_checkpoint(tmp_path):
    ov = _ov("rotate", "ground_truth") + ["evaluate.video.episodes=0"]
    run_stage("evaluate", run, overrides=ov, preset="smoke", root=tmp_path)
    d = json.loads((tmp_path / "metrics" / "eval" / "rotate" / "ground_truth.json").read_text())
    assert d["policy"]["source"] == "ground_truth" and d["hold_fraction"] == 0.0
    with pytest.raises(MissingPolicyError, match="models/policy/rotate/direct/gaussian-full"):
        run_stage("evaluate", run, overrides=_ov("rotate", "direct"), preset="smoke", root=tmp_path)


def test_evaluate_config_errors_are_one_line():
    with pytest.raises(ConfigError, match="evaluate.method='nope'"):
        load(["evaluate.method=nope"], preset="smoke")
    with pytest.raises(ConfigError, match="evaluate.task"):
        load(["evaluate.task=juggle"], preset="smoke")
    cfg = load(preset="smoke")
    demo_seed = episode_seed(cfg.run.seed, "demos", "rotate", 0, 1)  # demo 0, second attempt
    with pytest.raises(ConfigError, match="demonstration seeds"):
        check_held_out(cfg, [demo_seed])
    check_held_out(cfg, episode_seeds(load(["evaluate.episodes=20"], preset="smoke")))
    assert evaluation_sim_config(cfg.sim, ["distractors=2"]).distractors == 2
    with pytest.raises(ConfigError, match="evaluate.sim_overrides"):
        evaluation_sim_config(cfg.sim, ["no_such_key=1"])


@pytest.mark.parametrize("preset", ["smoke", "tiny", "small", "paper"])
def test_every_dag_method_has_its_policy_trained(preset):
    """Each ``pipeline.methods`` entry is an ``evaluate.methods`` entry whose policy ``pipeline.policies`` trains
    (so the evaluate matrix of dvc.yaml finds every checkpoint it needs)."""
    cfg = load(preset=preset)
    trained = {(p.labeler, p.head, p.variant) for p in cfg.pipeline.policies}
    for m in cfg.pipeline.methods:
        assert m in cfg.evaluate.methods, f"pipeline.methods names {m!r}, not in evaluate.methods"
        spec = cfg.evaluate.methods[m]
        if spec.source == "checkpoint":
            assert (spec.labeler, spec.head, spec.variant) in trained, f"{preset}: no training for method {m}"
