"""The train_policy stage on synthetic labeled videos: outputs, Policy.load / predict, resume after a kill."""
import json
from functools import partial

import numpy as np
import pytest
import torch

from motionfield.label.dataset import LabelFormatError
from motionfield.policy import Observation, Policy, PolicyInputError
from motionfield.policy.pipeline import run
from motionfield.policy.train import TrainHooks
from motionfield.stage import run_stage
from motionfield.train_utils import CheckpointFileError
from tests.policy import fake

TASK, LABELER = "push", "oracle"
pytestmark = pytest.mark.slow  # each test trains at least one (smoke-sized) policy


def _overrides(**kw):
    base = {"policy.task": TASK, "policy.labeler": LABELER, **kw}
    return [f"{k}={v}" for k, v in base.items()]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """Root with a synthetic dataset and both heads trained on it (smoke preset)."""
    root = tmp_path_factory.mktemp("policy")
    fake.write_dataset(root, TASK, LABELER, videos=5, frames=8)
    metrics = {h: run_stage("train_policy", run, _overrides(**{"policy.head": h}), root=root)
               for h in ("gaussian", "diffusion")}
    return root, metrics


def _obs(lv, t=0):
    return Observation(rgb=lv.rgb[t], depth=lv.depth[t], mask_object=lv.mask_object[t],
                       mask_target=lv.mask_target[t], K=lv.K)


@pytest.mark.parametrize("head", ["gaussian", "diffusion"])
def test_stage_writes_a_self_describing_policy(trained, head):
    root, metrics = trained
    out = root / "models" / "policy" / TASK / LABELER / f"{head}-full"
    assert sorted(p.name for p in out.iterdir()) == ["metrics.json", "policy.pt"]
    m = json.loads((out / "metrics.json").read_text())
    assert m == pytest.approx(metrics[head])
    assert m["val/videos"] == 1 and m["train/steps"] == 30
    assert m["val/motion_epe_mm"] < m["val/zero_motion_epe_mm"]  # it learned something
    assert not (root / "models" / "policy_resume").exists() or not any((root / "models" / "policy_resume").rglob("*.pt"))
    policy = Policy.load(out)
    assert policy.cfg.head == head and policy.meta["task"] == TASK and len(policy.meta["val_videos"]) == 1
    assert policy.meta["label_stride"] == 1 and policy.horizon_frames == policy.cfg.horizon  # stride 1 labels


@pytest.mark.parametrize("head", ["gaussian", "diffusion"])
def test_predict_at_the_observation_resolution(trained, head):
    root, _ = trained
    policy = Policy.load(root / "models" / "policy" / TASK / LABELER / f"{head}-full")
    lv = fake.make_video("test", 99, frames=2)
    obs = _obs(lv)
    out = policy.predict(obs, seed=3)
    assert out.field.shape == (4, fake.H, fake.W) and out.field.dtype == np.float32
    assert (out.mask == obs.mask_object).all()
    assert (out.field[:, ~out.mask] == 0).all() and np.isfinite(out.field).all()
    z = out.field[0, out.mask]
    assert np.abs(z - fake.Z_OBJ).max() < 0.05  # depth in metres near the object's
    np.testing.assert_array_equal(out.field, policy.predict(obs, seed=3).field)  # deterministic
    # Any resolution: a 2x upsampled observation gives the same field (up to resampling) at 2x.
    up = lambda a: np.repeat(np.repeat(a, 2, axis=0), 2, axis=1)
    K2 = obs.K.copy()
    K2[:2] *= 2
    K2[:2, 2] += 0.5
    big = policy.predict(Observation(up(obs.rgb), up(obs.depth), up(obs.mask_object), up(obs.mask_target), K2),
                         seed=3)
    assert big.field.shape == (4, 2 * fake.H, 2 * fake.W)
    m = out.mask & (big.mask[::2, ::2])
    assert np.abs(big.field[1:, ::2, ::2][:, m] - out.field[1:, m]).mean() < 0.5 * np.abs(out.field[1:, m]).mean() + 1e-4


def test_predict_rejects_bad_observations(trained):
    root, _ = trained
    policy = Policy.load(root / "models" / "policy" / TASK / LABELER / "gaussian-full")
    lv = fake.make_video("test", 98, frames=1)
    obs = _obs(lv)
    with pytest.raises(PolicyInputError, match="empty"):
        policy.predict(Observation(obs.rgb, obs.depth, np.zeros_like(obs.mask_object), obs.mask_target, obs.K))
    with pytest.raises(PolicyInputError, match="rgb"):
        policy.predict(Observation(obs.rgb[:10], obs.depth, obs.mask_object, obs.mask_target, obs.K))
    with pytest.raises(PolicyInputError, match="T_bc"):
        policy.predict(Observation(obs.rgb, obs.depth, obs.mask_object, obs.mask_target, obs.K, T_bc=np.eye(3)))


def test_policy_fit_reproduces_the_stages_validation(trained, tmp_path):
    """``diagnostics policy`` reruns the stage's validation on the checkpoint's own split (all 8 val frames here),
    and refuses labels the policy was not trained on."""
    from motionfield.policy.diagnostics import main, policy_fit

    root, metrics = trained
    ckpt = root / "models" / "policy" / TASK / LABELER / "gaussian-full"
    labels = root / "data" / "labels" / TASK / LABELER
    fit = policy_fit(ckpt, labels, max_train_frames=10)
    val = {k: v for k, v in metrics["gaussian"].items() if k.startswith("val/") and k != "val/videos"}
    assert {k: fit[k] for k in val} == pytest.approx(val, rel=1e-4)
    assert fit["train/frames"] == 10 and fit["val/yawing_frames"] > 0 and "train/yaw_gain" in fit
    assert fit["val/rigid_speed_reference_mm"] > 0 and np.isfinite(fit["val/rigid_translation_gain"])
    other = fake.write_dataset(tmp_path, TASK, LABELER, videos=6, frames=8)
    with pytest.raises(ValueError, match="not the labels"):
        policy_fit(ckpt, other)
    assert main(["policy", str(ckpt), str(labels), "--train-frames", "4", "--json", str(tmp_path / "f.json")]) == 0
    assert json.loads((tmp_path / "f.json").read_text())["train/frames"] == 4
    assert main(["policy", str(ckpt), str(labels), "--span", "0:0.5", "--json", str(tmp_path / "h.json")]) == 0
    half, full = json.loads((tmp_path / "h.json").read_text()), policy_fit(ckpt, labels, max_train_frames=0)
    assert 0 < half["val/frames"] < full["val/frames"] and 0 < half["train/frames"] < full["train/frames"]


def test_policy_fit_compares_the_predicted_rigid_motion_with_the_labels(trained, monkeypatch):
    """A policy that predicted its labels exactly would get gain 1 and no error, on the frames it is asked
    about (the predictions must line up with the labels frame by frame); one that predicts no motion, gain 0."""
    from motionfield.policy import diagnostics, train

    root, _ = trained
    ckpt = root / "models" / "policy" / TASK / LABELER / "gaussian-full"
    labels = root / "data" / "labels" / TASK / LABELER

    def labels_as_prediction(scale):
        def fake(model, batcher, idx, batch_size, seed):
            return {"val/frames": float(len(idx))}, batcher.fs.field[idx] * np.array([1, scale, scale, scale],
                                                                                       np.float32)[:, None, None]
        return fake

    monkeypatch.setattr(train, "validate", labels_as_prediction(1.0))
    exact = diagnostics.policy_fit(ckpt, labels, max_train_frames=7)
    monkeypatch.setattr(train, "validate", labels_as_prediction(0.0))
    still = diagnostics.policy_fit(ckpt, labels, max_train_frames=7)
    for split in ("train", "val"):
        assert exact[f"{split}/rigid_translation_gain"] == pytest.approx(1.0)
        assert exact[f"{split}/rigid_translation_err_mm"] == pytest.approx(0.0, abs=1e-6)
        assert exact[f"{split}/rigid_tilt_err_deg"] == pytest.approx(0.0, abs=1e-6)
        assert still[f"{split}/rigid_translation_gain"] == pytest.approx(0.0, abs=1e-9)
        assert still[f"{split}/rigid_translation_err_mm"] == pytest.approx(exact[f"{split}/rigid_speed_reference_mm"])


def test_bad_checkpoint_and_missing_labels_name_the_file(tmp_path):
    bad = tmp_path / "policy.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(CheckpointFileError, match=str(bad)):
        Policy.load(bad)
    torch.save({"format": "something.else"}, bad)
    with pytest.raises(CheckpointFileError, match="not a policy checkpoint"):
        Policy.load(bad)
    with pytest.raises(FileNotFoundError):
        Policy.load(tmp_path / "nothing")
    with pytest.raises(LabelFormatError, match="data/labels/push/oracle"):
        run_stage("train_policy", run, _overrides(), root=tmp_path)


class _Killed(Exception):
    pass


def _kill_at(step):
    def hook(done):
        if done == step:
            raise _Killed(step)
    return hook


def test_resume_after_a_kill_continues_exactly(tmp_path):
    """Kill after step 8 (resume checkpoint at 5), re-run: resumes at 5 and ends with the same weights as an
    uninterrupted run."""
    fake.write_dataset(tmp_path, TASK, LABELER, videos=3, frames=6)
    ov = _overrides(**{"policy.head": "diffusion", "policy.optim.steps": 12, "policy.train.figures": 0,
                       "policy.train.checkpoint_every_steps": 5})
    messages = []
    with pytest.raises(_Killed):
        run_stage("train_policy", partial(run, hooks=TrainHooks(on_step=_kill_at(8))), ov, root=tmp_path)
    resume = list((tmp_path / "models" / "policy_resume").rglob("resume.pt"))
    assert len(resume) == 1 and not (tmp_path / "models" / "policy" / TASK).exists()
    run_stage("train_policy", partial(run, hooks=TrainHooks(message=messages.append)), ov, root=tmp_path)
    assert any("at step 5/12" in m for m in messages)
    assert not list((tmp_path / "models" / "policy_resume").rglob("resume.pt"))
    resumed = Policy.load(tmp_path / "models" / "policy" / TASK / LABELER / "diffusion-full").model.state_dict()

    fresh_root = tmp_path / "fresh"
    fake.write_dataset(fresh_root, TASK, LABELER, videos=3, frames=6)
    run_stage("train_policy", run, ov, root=fresh_root)
    fresh = Policy.load(fresh_root / "models" / "policy" / TASK / LABELER / "diffusion-full").model.state_dict()
    assert fresh.keys() == resumed.keys()
    assert all(torch.equal(fresh[k], resumed[k]) for k in fresh)


def test_variant_writes_its_own_folder_with_its_config(tmp_path):
    fake.write_dataset(tmp_path, TASK, LABELER, videos=2, frames=4)
    run_stage("train_policy", run, _overrides(**{"policy.head": "diffusion", "policy.variant": "no_masked_noise",
                                                 "policy.optim.steps": 3, "policy.train.figures": 0}), root=tmp_path)
    p = Policy.load(tmp_path / "models" / "policy" / TASK / LABELER / "diffusion-no_masked_noise")
    assert p.cfg.diffusion.masked_noise is False and p.meta["variant"] == "no_masked_noise"


def test_a_policy_with_a_vertical_unit_turns_about_the_observations_up():
    """A rigid policy with ``vertical_unit_deg`` needs the camera pose and its prediction depends on it."""
    from dataclasses import replace

    from motionfield.config import load
    from motionfield.geometry import make_T, so3_exp
    from motionfield.policy.data import Normalizer, build_frameset
    from motionfield.policy.model import PolicyModel

    pcfg = load(preset="smoke").policy
    pcfg = replace(pcfg, head="gaussian", output="rigid", rigid=replace(pcfg.rigid, vertical_unit_deg=20.0))
    torch.manual_seed(0)
    policy = Policy(PolicyModel(pcfg, Normalizer.fit(build_frameset([fake.make_video("ep", 0, 2)], pcfg), pcfg.norm)))
    obs = _obs(fake.make_video("test", 97, frames=1))
    with pytest.raises(PolicyInputError, match="T_bc"):
        policy.predict(obs)
    a = policy.predict(replace(obs, T_bc=np.eye(4))).field
    b = policy.predict(replace(obs, T_bc=make_T(so3_exp(np.array([1.2, 0.0, 0.0])), np.zeros(3)))).field
    np.testing.assert_array_equal(a[0], b[0])                     # the same depth
    assert np.abs(a[1:] - b[1:]).max() > 1e-4                     # another vertical: another rotation
    bad = np.eye(4)
    bad[3, 0] = 1.0
    with pytest.raises(PolicyInputError, match="rigid transform"):
        policy.predict(replace(obs, T_bc=bad))


def test_policy_seed_stands_in_for_the_run_seed(tmp_path):
    """``policy.seed`` trains exactly what ``run.seed`` of that value trains (and is recorded); -1 = run.seed."""
    fake.write_dataset(tmp_path, TASK, LABELER, videos=3, frames=4)
    ov = {"policy.head": "gaussian", "policy.optim.steps": 3, "policy.train.figures": 0}
    folder = tmp_path / "models" / "policy" / TASK / LABELER / "gaussian-full"
    weights = []
    for extra in ({"policy.seed": 5}, {"run.seed": 5}, {}):
        run_stage("train_policy", run, _overrides(**ov, **extra), root=tmp_path)
        p = Policy.load(folder)
        weights.append(p.model.state_dict())
        assert p.meta["seed"] == (5 if extra else 0)
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])
    assert not all(torch.equal(weights[0][k], weights[2][k]) for k in weights[0])
