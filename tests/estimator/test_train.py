import copy
import math

import numpy as np
import pytest
import torch

from motionfield.config import to_dict
from motionfield.estimator import train as T
from motionfield.train_utils import EMA, warmup_cosine
from motionfield.estimator.model import MotionFieldEstimator
from motionfield.estimator.data import EpochSampler, epoch_order


def _trainer(cfg, samples, tmp_path, **kw):
    return T.Trainer(cfg, {"estimator": to_dict(cfg)}, samples[:16], samples[16:24], seed=0,
                     out_dir=tmp_path / "out", resume_dir=tmp_path / "resume" / "k", resume_key="k",
                     device=torch.device("cpu"), **kw)


@pytest.fixture()
def cfg(est_cfg):
    c = copy.deepcopy(est_cfg)
    c.train.checkpoint_every_steps = 1
    c.train.figures = 0
    return c


def test_lr_schedule_warmup_then_cosine():
    f = [warmup_cosine(s, 100, 10, 0.1) for s in range(101)]
    assert f[0] == pytest.approx(0.1) and f[9] == pytest.approx(1.0)
    assert all(a >= b for a, b in zip(f[10:], f[11:])) and f[100] == pytest.approx(0.1)


def test_masked_huber_ignores_unmasked_pixels():
    pred, tgt = torch.zeros(1, 2, 4, 4), torch.zeros(1, 2, 4, 4)
    mask = torch.zeros(1, 1, 4, 4)
    mask[..., :2, :] = 1
    tgt[..., 2:, :] = 100.0
    assert T.masked_huber(pred, tgt, mask, 1.0).item() == 0.0
    tgt[:, 0, 0, 0] = 3.0  # one pixel of one channel: Huber(3) = 2.5, averaged over 8 px x 2 ch
    assert T.masked_huber(pred, tgt, mask, 1.0).item() == pytest.approx(2.5 / 16)


def test_ema_is_updated_and_lags_the_model():
    net = torch.nn.Linear(2, 2)
    ema = EMA(net, 0.9)
    w0 = net.weight.detach().clone()
    with torch.no_grad():
        net.weight.add_(1.0)
    for _ in range(3):
        ema.update(net)
    w = ema.module.weight
    assert ema.updates == 3 and not torch.allclose(w, w0) and not torch.allclose(w, net.weight)


def test_sampler_splits_ranks_disjointly_and_skips_for_resume():
    sizes = [8, 8, 5]
    a = EpochSampler(sizes, 4, seed=0, rank=0, world=2)
    b = EpochSampler(sizes, 4, seed=0, rank=1, world=2)
    ia, ib = a.indices(), b.indices()
    assert len(ia) == len(ib) == 8 and not set(ia) & set(ib)
    a.set_epoch(0, skip_batches=1)
    np.testing.assert_array_equal(a.indices(), ia[4:])
    assert sorted(epoch_order(sizes, 0, 1, 2)) == list(range(21))
    assert not np.array_equal(epoch_order(sizes, 0, 1, 2), epoch_order(sizes, 0, 2, 2))
    with pytest.raises(ValueError, match="fewer than one batch"):
        EpochSampler([3], 4, seed=0)


@pytest.mark.slow
def test_training_reduces_the_loss(cfg, samples, tmp_path):
    tr = _trainer(cfg, samples, tmp_path)
    tr.total_steps = 10 ** 6
    batch = next(iter(tr._loader(tr.train_ds, 8, tr.sampler)))
    first = tr.train_step(batch)
    for _ in range(25):
        last = tr.train_step(batch)
    assert set(last) == {"depth", "motion", "total", "grad_norm"}
    assert last["total"] < 0.95 * first["total"] and last["motion"] < 0.7 * first["motion"]


def _weights(path):
    return torch.load(path, weights_only=True)["model"]


@pytest.mark.slow
def test_resume_after_a_kill_gives_the_uninterrupted_result(cfg, samples, tmp_path, monkeypatch):
    ref = _trainer(cfg, samples, tmp_path / "ref").fit()
    orig = T.Trainer.train_step

    def killed(self, batch):
        if self.state.step == 3:  # 2 batches per epoch: killed before epoch 2's second batch
            raise KeyboardInterrupt
        return orig(self, batch)

    monkeypatch.setattr(T.Trainer, "train_step", killed)
    with pytest.raises(KeyboardInterrupt):
        _trainer(cfg, samples, tmp_path / "run").fit()
    assert (tmp_path / "run/resume/k/last.pt").is_file() and not (tmp_path / "run/out").exists()
    monkeypatch.setattr(T.Trainer, "train_step", orig)
    tr = _trainer(cfg, samples, tmp_path / "run")
    tr._try_resume()
    assert tr.state.step == 3 and tr.state.epoch == 1 and tr.state.batch_in_epoch == 1
    res = _trainer(cfg, samples, tmp_path / "run").fit()
    assert res.steps == ref.steps == 4 and res.best_epoch == ref.best_epoch
    for name in ("best.pt", "last.pt"):
        a, b = _weights(tmp_path / "ref/out" / name), _weights(tmp_path / "run/out" / name)
        for k in a:
            torch.testing.assert_close(a[k], b[k], atol=1e-6, rtol=1e-5)
    assert res.final["motion_epe_mm"] == pytest.approx(ref.final["motion_epe_mm"], rel=1e-4)
    assert not (tmp_path / "run/resume").exists()              # cleaned up on completion


def test_resume_checkpoint_of_another_run_is_refused(cfg, samples, tmp_path):
    tr = _trainer(cfg, samples, tmp_path)
    tr._save_resume()
    other = _trainer(cfg, samples, tmp_path)
    other.resume_key = "different"
    with pytest.raises(T.CheckpointError, match="another config or dataset"):
        other.fit()


def test_nan_loss_stops_naming_the_step_and_keeps_no_nan_weights(cfg, samples, tmp_path, monkeypatch):
    orig = T.loss_terms

    def nan_at_3(model, raw, enc, batch, c):
        out = orig(model, raw, enc, batch, c)
        if model.training and tr.state.step == 3:
            out["total"] = out["total"] * float("nan")
        return out

    monkeypatch.setattr(T, "loss_terms", nan_at_3)
    tr = _trainer(cfg, samples, tmp_path)
    with pytest.raises(T.NonFiniteLossError, match="at step 3 "):
        tr.fit()
    assert not (tmp_path / "out").exists()
    best = tmp_path / "resume/k/best.pt"                         # from epoch 1 (steps 1-2): finite
    assert all(torch.isfinite(v).all() for v in _weights(best).values() if v.dtype.is_floating_point)


def test_nan_validation_is_never_saved_as_best(cfg, samples, tmp_path, monkeypatch):
    monkeypatch.setattr(T, "evaluate", lambda *a, **k: {"motion_epe_mm": math.nan, "depth_mae_mm": 1.0,
                                                        "loss_depth": 1.0, "loss_motion": 1.0,
                                                        "motion_epe_median_mm": math.nan})
    with pytest.raises(T.NonFiniteLossError, match="validation"):
        _trainer(cfg, samples, tmp_path).fit()
    assert not (tmp_path / "resume/k/best.pt").exists()


def test_outputs_load_and_carry_config(cfg, samples, tmp_path):
    res = _trainer(cfg, samples, tmp_path).fit()
    m = MotionFieldEstimator.load(res.files["best"])
    assert m.cfg == cfg
    ck = torch.load(res.files["best"], weights_only=True)
    assert ck["normalisation"] == to_dict(cfg.norm) and "optimizer" not in ck
    assert res.files["metrics"].is_file() and len(res.final) and res.steps == 4
