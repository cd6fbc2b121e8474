import numpy as np
import pytest
import torch

from motionfield.estimator.config import EstimatorConfig, UNetConfig
from motionfield.estimator.data import EstimatorDataset
from motionfield.estimator.model import CheckpointError, MotionFieldEstimator, intrinsics_channels
from motionfield.train_utils import save_checkpoint
from motionfield.config import to_dict
from motionfield.estimator.model import CHECKPOINT_FORMAT, CHECKPOINT_VERSION


def _cfg(variant="full"):
    return EstimatorConfig(intrinsics_map=variant, model=UNetConfig(base_channels=8, channel_mults=[1, 2, 4, 8, 16]))


@pytest.mark.parametrize("variant, channels", [("full", 10), ("coords", 8), ("inv_focal", 8), ("none", 6)])
def test_input_channels_per_intrinsics_variant(variant, channels):
    assert MotionFieldEstimator(_cfg(variant)).in_channels == channels


def test_predict_any_size_physical_units_and_zero_off_mask(sample):
    model = MotionFieldEstimator(_cfg())
    H, W = 30, 45
    rng = np.random.default_rng(0)
    depth = np.where(rng.random((H, W)) < 0.6, 0.5, 0.0).astype(np.float32)
    mask = depth > 0
    flow = rng.normal(size=(3, H, W)).astype(np.float32) * 0.001
    flow[:, 0, 0] = np.nan                                   # unknown track: ignored
    K = np.array([[200.0, 0, 22], [0, 200.0, 15], [0, 0, 1]])
    d, m = model.predict(depth, flow, mask, K)
    assert d.shape == (H, W) and m.shape == (3, H, W) and d.dtype == np.float32
    assert np.isfinite(d).all() and np.isfinite(m).all()
    assert not d[~mask].any() and not m[:, ~mask].any()
    # untrained net: depth = residual around the input depth (near 0.5 m), motion small
    assert np.abs(d[mask] - 0.5).max() < 0.5
    db, mb = model.predict_batch(depth[None].repeat(3, 0), flow[None].repeat(3, 0), mask[None].repeat(3, 0), K,
                                 batch_size=2)
    np.testing.assert_allclose(db[2], d, atol=1e-5)
    np.testing.assert_allclose(mb[1], m, atol=1e-6)


def test_scaling_round_trip_decode_of_targets_is_ground_truth(samples, est_cfg):
    """The normalisation inside the model is consistent: decoding the training targets gives back the GT."""
    model = MotionFieldEstimator(est_cfg)
    ds = EstimatorDataset(samples, est_cfg, seed=0)
    items = [ds[i] for i in range(4)]
    b = {k: torch.from_numpy(np.stack([it[k] for it in items])) for k in items[0]}
    enc = model.encode(b["depth"], b["flow"], b["mask"], b["valid"], b["K"], b["imap"])
    d, m = model.decode(model.targets(b["gt_depth"], b["gt_motion"], enc), enc)
    mask = b["mask"]
    torch.testing.assert_close(d[mask], b["gt_depth"][mask], atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(m.permute(1, 0, 2, 3)[:, mask], b["gt_motion"].permute(1, 0, 2, 3)[:, mask],
                               atol=1e-6, rtol=1e-5)
    # z_ref is the median of the valid input depth
    z = b["depth"][0][(b["depth"][0] > 0) & mask[0]]
    assert enc.z_ref[0].item() == pytest.approx(z.median().item())


def test_intrinsics_map_from_geometry():
    K = np.array([[[250.0, 0, 31.5], [0, 240.0, 31.5], [0, 0, 1]]])
    im = intrinsics_channels(K, 64, 64, "full", 500.0)
    assert im.shape == (1, 4, 64, 64)
    assert im[0, 1, 0, 63] == pytest.approx((63 - 31.5) / 250.0)


def _payload(cfg, model):
    return {"format": CHECKPOINT_FORMAT, "format_version": CHECKPOINT_VERSION, "estimator_config": to_dict(cfg),
            "model": model.state_dict()}


def test_load_round_trip_and_bad_checkpoints(tmp_path):
    cfg = _cfg("coords")
    model = MotionFieldEstimator(cfg)
    p = save_checkpoint(tmp_path / "ok.pt", _payload(cfg, model))
    loaded = MotionFieldEstimator.load(p)
    assert loaded.cfg == cfg and not loaded.training
    for k, v in model.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[k], v)

    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint at all")
    with pytest.raises(CheckpointError, match="junk.pt: not a readable estimator checkpoint"):
        MotionFieldEstimator.load(tmp_path / "junk.pt")
    (tmp_path / "trunc.pt").write_bytes(p.read_bytes()[:1000])
    with pytest.raises(CheckpointError, match="trunc.pt"):
        MotionFieldEstimator.load(tmp_path / "trunc.pt")
    torch.save({"format": "motionfield.policy"}, tmp_path / "policy.pt")
    with pytest.raises(CheckpointError, match="not an estimator checkpoint"):
        MotionFieldEstimator.load(tmp_path / "policy.pt")
    bad = _payload(cfg, model)
    bad["estimator_config"]["model"]["widths"] = 3               # a config of another code version
    torch.save(bad, tmp_path / "other_cfg.pt")
    with pytest.raises(CheckpointError, match="other_cfg.pt: written with an estimator config"):
        MotionFieldEstimator.load(tmp_path / "other_cfg.pt")
    bad = _payload(cfg, model)
    bad["estimator_config"]["intrinsics_map"] = "full"            # weights of another input layout
    torch.save(bad, tmp_path / "mismatch.pt")
    with pytest.raises(CheckpointError, match="mismatch.pt: weights do not fit"):
        MotionFieldEstimator.load(tmp_path / "mismatch.pt")
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        MotionFieldEstimator.load(tmp_path / "missing.pt")


def test_flow3d_from_frames_looks_up_the_nearest_frame1_pixel():
    from motionfield.estimator.model import flow3d_from_frames

    d0 = np.full((4, 5), 0.5, np.float32)
    d0[0, 0] = 0.0
    d1 = np.arange(20, dtype=np.float32).reshape(4, 5) / 10 + 0.1
    d1[3, 4] = 0.0
    fl = np.zeros((2, 4, 5), np.float32)
    fl[0] += 1.2                  # one column right (rounded)
    fl[1, 2, 2] = 0.6             # (2,2) -> row 3, col 3
    fl[0, 1, 1] = np.nan
    flow, valid = flow3d_from_frames(d0, d1, fl, lookup="nearest")
    assert not valid[0, 0] and not valid[1, 1] and not valid[:, 4].any()       # hole, NaN, leaves the image
    assert flow[2, 2, 2] == pytest.approx(d1[3, 3] - 0.5) and flow[2, 1, 2] == pytest.approx(d1[1, 3] - 0.5)
    assert not valid[3, 3] and not flow[:, ~valid].any()                       # lands on the frame-1 hole (3, 4)
    fb, vb = flow3d_from_frames(d0, d1, fl)           # default: edge-aware bilinear; 10 cm per column is an edge
    assert (vb == valid).all() and fb[2, 1, 2] == pytest.approx(flow[2, 1, 2])
    fb, vb = flow3d_from_frames(d0, d1, fl, edge_tol_m=0.2)   # a ramp: end (3.2, 1) reads 0.8 col 3 + 0.2 col 4
    assert (vb == valid).all() and fb[2, 1, 2] == pytest.approx(0.8 * d1[1, 3] + 0.2 * d1[1, 4] - 0.5)


def test_flow_scalings_registry_matches_config_names():
    from motionfield.estimator.config import FLOW_SCALING_NAMES
    from motionfield.estimator.model import FLOW_SCALINGS

    assert set(FLOW_SCALINGS) == set(FLOW_SCALING_NAMES)


def test_learned_rigid_base_trains_its_track_weights(samples, est_cfg, tmp_path):
    """With ``motion_base: learned_rigid`` the motion head has a weight channel, the loss reaches it through the
    differentiable fit, and predict works as for the fixed bases."""
    import dataclasses

    from motionfield.estimator.train import loss_terms

    cfg = dataclasses.replace(est_cfg, norm=dataclasses.replace(est_cfg.norm, motion_base="learned_rigid"))
    model = MotionFieldEstimator(cfg)
    ds = EstimatorDataset(samples, cfg, seed=0)
    items = [ds[i] for i in range(4)]
    b = {k: torch.from_numpy(np.stack([it[k] for it in items])) for k in items[0]}
    enc = model.encode(b["depth"], b["flow"], b["mask"], b["valid"], b["K"], b["imap"])
    assert enc.motion_base is None and enc.lift is not None
    raw = model(enc.x)
    assert raw["motion"].shape[1] == 3 and raw["weight"].shape[1] == 1
    terms = loss_terms(model, raw, enc, b, cfg)
    assert set(terms) == {"depth", "motion", "motion_base", "total"}
    terms["total"].backward()
    head = model.net.head_out["motion"].weight.grad
    assert torch.isfinite(head).all() and head[3].abs().sum() > 0          # the weight channel is trained
    assert model.learned_motion_base(raw, enc) is enc.learned_cache[1]          # fitted once per output
    d, m = model.predict(b["depth"][0].numpy(), b["flow"][0].numpy(), b["mask"][0].numpy(), b["K"][0].numpy(),
                         b["valid"][0].numpy())
    assert np.isfinite(m).all() and np.abs(m).max() < 1.0
    # a checkpoint of it round-trips (the 4-channel motion head) and predicts the same
    path = tmp_path / "lr.pt"
    save_checkpoint(path, {"format": CHECKPOINT_FORMAT, "format_version": CHECKPOINT_VERSION,
                           "model": model.state_dict(), "estimator_config": to_dict(cfg),
                           "data": {"height": 32, "width": 32}})
    again = MotionFieldEstimator.load(path)
    assert again.learned_base
    d2, m2 = again.predict(b["depth"][0].numpy(), b["flow"][0].numpy(), b["mask"][0].numpy(), b["K"][0].numpy(),
                           b["valid"][0].numpy())
    np.testing.assert_allclose(m2, m, atol=1e-6)


def test_a_config_dict_from_before_track_end_depth_and_base_alpha_still_loads():
    from motionfield.estimator.model import estimator_config_from_dict

    d = to_dict(EstimatorConfig())
    del d["augment"]["track_end_depth"], d["loss"]["base_alpha"]
    cfg = estimator_config_from_dict(d)
    assert cfg.norm.motion_base == "rigid" and cfg.augment.track_end_depth.enabled and cfg.loss.base_alpha == 1.0


def test_residual_gain_zero_gives_the_rigid_motion_base_alone():
    model = MotionFieldEstimator(_cfg())
    assert model.cfg.norm.motion_base == "rigid"
    H, W = 24, 24
    depth = np.full((H, W), 0.5, np.float32)
    mask = np.ones((H, W), bool)
    flow = np.zeros((3, H, W), np.float32)
    flow[0] = 1.0                                            # every track 1 px right, no depth change
    K = np.array([[200.0, 0, 12], [0, 200.0, 12], [0, 0, 1]])
    _, m_full = model.predict(depth, flow, mask, K)
    model.residual_gain = 0.0
    try:
        _, m_base = model.predict(depth, flow, mask, K)
    finally:
        model.residual_gain = 1.0
    np.testing.assert_allclose(m_base[0], 0.5 / 200.0, rtol=1e-4)   # the rigid fit: a 2.5 mm translation in x
    np.testing.assert_allclose(m_base[1:], 0.0, atol=1e-7)
    assert np.abs(m_full - m_base).max() > 1e-5                     # the untrained residual is not zero
