import numpy as np
import pytest
import torch

from motionfield.config import load
from motionfield.policy.config import AugmentConfig
from motionfield.policy.data import FrameBatcher, Normalizer, build_frameset
from motionfield.policy.model import HEADS, PolicyModel, decode_field, encode_field, masked_huber
from tests.policy import fake


@pytest.fixture(scope="module")
def setup():
    pcfg = load(preset="smoke").policy
    fs = build_frameset([fake.make_video(f"ep{i}", i, frames=4) for i in range(2)], pcfg)
    norm = Normalizer.fit(fs, pcfg.norm)
    return pcfg, fs, norm, FrameBatcher(fs, pcfg.intrinsics_map, norm.f_ref)


def _model(pcfg, norm, **kw):
    from dataclasses import replace

    torch.manual_seed(0)
    cfg = replace(pcfg, **kw)
    return PolicyModel(cfg, norm).eval()


def test_field_scaling_roundtrip(setup):
    pcfg, fs, norm, b = setup
    batch = b.batch(np.arange(4))
    m = _model(pcfg, norm, head="gaussian")
    enc = m.encode(batch)
    assert enc.x.shape == (4, 12, pcfg.height, pcfg.width) and torch.isfinite(enc.x).all()
    assert torch.allclose(enc.z_ref, torch.full((4,), fake.Z_OBJ))
    back = decode_field(encode_field(batch.field, enc, norm), enc, norm)
    mask = batch.mask_object[:, None].expand(-1, 4, -1, -1)
    assert torch.allclose(back[mask], batch.field[mask], atol=1e-6)
    assert (back[~mask] == 0).all()


def test_masked_huber_ignores_off_mask():
    pred, tgt = torch.zeros(2, 4, 5, 6), torch.zeros(2, 4, 5, 6)
    mask = torch.zeros(2, 5, 6, dtype=torch.bool)
    mask[:, 1:3, 1:3] = True
    pred[:, :, 0, 0] = 100.0  # off the mask
    assert masked_huber(pred, tgt, mask, 3.0, 1.0)["total"] == 0
    pred[:, 1:, 1, 1] = 0.5
    t = masked_huber(pred, tgt, mask, 3.0, 1.0)
    assert t["depth"] == 0 and t["total"] == pytest.approx(3.0 * t["motion"].item())


@pytest.mark.parametrize("head", HEADS.names())
def test_every_head_trains_and_predicts_on_the_mask(setup, head):
    pcfg, fs, norm, b = setup
    m = _model(pcfg, norm, head=head).train()
    batch = b.train_batch(0, 4, 0, 1, 0, AugmentConfig())
    terms = m(batch, torch.Generator().manual_seed(0))
    assert set(terms) >= {"depth", "motion", "total"} and torch.isfinite(terms["total"])
    terms["total"].backward()
    assert all(torch.isfinite(p.grad).all() for p in m.parameters() if p.grad is not None)
    m.eval()
    test = b.batch(np.arange(3))
    out = m.predict(test, torch.Generator().manual_seed(1))
    assert out.shape == (3, 4, pcfg.height, pcfg.width) and torch.isfinite(out).all()
    assert (out[~test.mask_object[:, None].expand(-1, 4, -1, -1)] == 0).all()


def test_diffusion_is_deterministic_given_the_seed(setup):
    pcfg, fs, norm, b = setup
    m = _model(pcfg, norm, head="diffusion")
    test = b.batch(np.arange(2))
    a = m.predict(test, torch.Generator().manual_seed(5))
    assert torch.equal(a, m.predict(test, torch.Generator().manual_seed(5)))
    assert not torch.equal(a, m.predict(test, torch.Generator().manual_seed(6)))


@pytest.mark.parametrize("masked", [True, False])
def test_masked_noise_switch(setup, masked, monkeypatch):
    """With masked noise the U-Net never sees noise off the object mask (training and sampling)."""
    from dataclasses import replace

    pcfg, fs, norm, b = setup
    m = _model(pcfg, norm, head="diffusion", diffusion=replace(pcfg.diffusion, masked_noise=masked))
    seen = []
    orig = m.head._denoise
    monkeypatch.setattr(m.head, "_denoise", lambda enc, x_t, t: (seen.append((x_t, enc.mask)), orig(enc, x_t, t))[1])
    batch = b.batch(np.arange(2))
    m.train()(batch, torch.Generator().manual_seed(0))
    m.eval().predict(batch, torch.Generator().manual_seed(0))
    assert len(seen) == 1 + pcfg.diffusion.inference_steps
    off = [(x_t * (1 - mk)).abs().max().item() for x_t, mk in seen]
    assert (max(off) == 0) if masked else (min(off) > 0)


def test_epsilon_prediction_trains(setup):
    from dataclasses import replace

    pcfg, fs, norm, b = setup
    m = _model(pcfg, norm, head="diffusion", diffusion=replace(pcfg.diffusion, prediction="epsilon")).train()
    terms = m(b.train_batch(0, 2, 0, 1, 0, AugmentConfig()), torch.Generator().manual_seed(0))
    assert torch.isfinite(terms["total"])
    assert torch.isfinite(m.eval().predict(b.batch(np.arange(2)), torch.Generator().manual_seed(0))).all()
