import numpy as np
import pytest
import torch

from motionfield.config import load
from motionfield.policy.config import AugmentConfig
from motionfield.policy.data import FrameBatcher, Normalizer, build_frameset
from motionfield.policy.model import (HEADS, OUTPUTS, PolicyModel, decode_field, encode_field, masked_huber,
                                     rigid_field, rotation_units)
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
    orig = m.head._raw
    monkeypatch.setattr(m.head, "_raw", lambda enc, x_t, t: (seen.append((x_t, enc.mask)), orig(enc, x_t, t))[1])
    batch = b.batch(np.arange(2))
    m.train()(batch, torch.Generator().manual_seed(0))
    m.eval().predict(batch, torch.Generator().manual_seed(0))
    assert len(seen) == 1 + pcfg.diffusion.inference_steps
    off = [(x_t * (1 - mk)).abs().max().item() for x_t, mk in seen]
    assert (max(off) == 0) if masked else (min(off) > 0)


def test_epsilon_prediction_trains(setup):
    from dataclasses import replace

    pcfg, fs, norm, b = setup
    m = _model(pcfg, norm, head="diffusion", output="field",
               diffusion=replace(pcfg.diffusion, prediction="epsilon")).train()
    terms = m(b.train_batch(0, 2, 0, 1, 0, AugmentConfig()), torch.Generator().manual_seed(0))
    assert torch.isfinite(terms["total"])
    assert torch.isfinite(m.eval().predict(b.batch(np.arange(2)), torch.Generator().manual_seed(0))).all()


def test_output_names_match_the_registry():
    from motionfield.policy.config import OUTPUT_NAMES

    assert set(OUTPUTS.names()) == set(OUTPUT_NAMES)


def test_rigid_field_is_the_se3_motion_about_the_centroid():
    from scipy.spatial.transform import Rotation

    from motionfield.geometry.batched import unproject_pixels

    rng = np.random.default_rng(0)
    h, w = 12, 16
    K = torch.tensor([[[20.0, 0, 8], [0, 20.0, 6], [0, 0, 1]]], dtype=torch.float64)
    z = torch.from_numpy(0.4 + 0.02 * rng.random((1, h, w)))
    P = unproject_pixels(z, K)                                  # 1,3,h,w
    mask = torch.zeros(1, 1, h, w, dtype=torch.float64)
    mask[..., 2:10, 3:13] = 1.0
    scale = 0.004
    v, w_units = np.array([0.5, -1.0, 2.0]), np.array([0.3, -0.2, 0.6])
    unit = np.deg2rad(2.0)
    pts = P[0].reshape(3, -1).T.numpy()[mask[0, 0].reshape(-1).bool().numpy()]
    c = pts.mean(0)
    R = Rotation.from_rotvec(w_units * unit).as_matrix()
    want = ((pts - c) @ R.T + c + v * scale) - pts             # metres
    field = rigid_field(torch.tensor([[*v, *w_units]], dtype=torch.float64), P, mask, scale, unit)
    got = field[0].reshape(3, -1).T.numpy()[mask[0, 0].reshape(-1).bool().numpy()] * scale
    assert np.allclose(got, want, atol=1e-9)
    assert (field[:, :, 0, 0] == 0).all()                      # off the mask


TWIST = torch.tensor([[0.4, -0.3, 0.8, 1.5, -0.7, 2.0], [-1.0, 0.2, 0.1, -0.4, 0.9, 0.3]])


TILTED_UP = torch.tensor([[0.0, -0.8, 0.6], [0.6, 0.0, -0.8]], dtype=torch.float64)   # world up, camera frame


def _rigid_label(setup, vertical_unit_deg=0.0, up=None, tilt=True, **rigid):
    """A rigid-output model and a label x0 of two frames made by the known twists ``TWIST`` at the label's depth:
    (model's output, enc, batch, label depth x0, label x0)."""
    from dataclasses import replace

    pcfg, fs, norm, b = setup
    m = _model(pcfg, norm, head="gaussian", output="rigid",
               rigid=replace(pcfg.rigid, vertical_unit_deg=vertical_unit_deg, tilt=tilt, **rigid))
    batch = b.batch(np.arange(2))
    if up is not None:
        batch.up = up
    enc = m.encode(batch)
    out = m.head.output
    depth = encode_field(batch.field, enc, norm)[:, :1]
    x0 = torch.cat([depth, rigid_field(TWIST, out._points(depth, enc), enc.mask, norm.motion_scale_m,
                                       out.to_radians(enc))], 1)
    return out, enc, batch, depth, x0


def test_rotation_units_scale_the_vertical_and_the_horizontal_parts_apart():
    up = TILTED_UP
    perp = torch.cross(up, torch.tensor([[1.0, 0, 0], [0, 1.0, 0]], dtype=torch.float64), dim=1)
    perp = perp / perp.norm(dim=1, keepdim=True)
    u, uv = np.deg2rad(0.5), np.deg2rad(10.0)
    S, S_inv = rotation_units(up, u, uv), rotation_units(up, 1.0 / u, 1.0 / uv)
    assert torch.allclose(S @ S_inv, torch.eye(3, dtype=torch.float64).expand(2, 3, 3), atol=1e-9)
    w = 0.2 * up + 0.01 * perp                                                  # yaw 0.2 rad, tilt 0.01 rad
    got = torch.einsum("bij,bj->bi", S, w)
    assert torch.allclose(got, 0.2 / uv * up + 0.01 / u * perp, atol=1e-9)
    assert torch.allclose(rotation_units(up, u, u), torch.eye(3, dtype=torch.float64) / u)   # one unit: isotropic


@pytest.mark.parametrize("up", [None, TILTED_UP])
def test_label_twist_in_vertical_units_recovers_the_twist(setup, up):
    """With a separate vertical unit the same votes mean a different rotation, which depends on where up is, and
    the twist loss's target is still the twist that made the label."""
    from motionfield.geometry import kabsch, rotation_angle

    out, enc, batch, depth, x0 = _rigid_label(setup, vertical_unit_deg=10.0, up=up)
    got, ok = out.label_twist(x0, enc, batch.mask_object, depth)
    assert ok.all() and torch.allclose(got, TWIST, atol=1e-4)
    iso = _rigid_label(setup, up=up)[4]
    assert (x0[:, 1:] - iso[:, 1:]).abs().max() > 0.1 * iso[:, 1:].abs().max()   # not the isotropic rotation
    # the rotation about up is TWIST's vertical component x 10 deg (+ the horizontal part's own projection)
    i, mk = 0, enc.mask[0, 0].bool().numpy()
    P = out._points(depth, enc)[i].numpy()[:, mk].T
    R = kabsch(P, P + x0[i, 1:].double().numpy()[:, mk].T * out.norm.motion_scale_m)[:3, :3]
    w = TWIST[i, 3:].double()
    upv = enc.up[i]
    want = (np.deg2rad(0.5) * (w - (w @ upv) * upv) + np.deg2rad(10.0) * (w @ upv) * upv).norm()
    assert np.degrees(rotation_angle(R)) == pytest.approx(np.degrees(want.item()), abs=1e-3)


def test_an_upright_policy_turns_about_the_vertical_only(setup):
    """``policy.rigid.tilt: false``: the predicted rotation is the votes' turn about up (their tilt dropped), the
    field is that motion, and the twist loss ignores the label's tilt."""
    from motionfield.geometry import kabsch
    from motionfield.geometry.batched import rotation_log

    out, enc, batch, depth, x0 = _rigid_label(setup, vertical_unit_deg=10.0, up=TILTED_UP, tilt=False)
    up = TILTED_UP.float()
    kept = out.upright(TWIST, enc)
    assert torch.equal(kept[:, :3], TWIST[:, :3])
    assert torch.allclose(kept[:, 3:], (TWIST[:, 3:] * up).sum(1, keepdim=True) * up, atol=1e-6)
    raw = {"depth": depth, "twist": TWIST[:, :, None, None].expand(-1, -1, *depth.shape[2:])}
    motion = out(raw, enc)[:, 1:]
    for i in range(2):
        mk = enc.mask[i, 0].bool().numpy()
        P = out._points(depth, enc)[i].numpy()[:, mk].T
        R = kabsch(P, P + motion[i].double().numpy()[:, mk].T * out.norm.motion_scale_m)[:3, :3]
        w = rotation_log(torch.from_numpy(R)[None])[0]
        assert torch.linalg.cross(w, TILTED_UP[i]).norm() < 1e-6 * max(1.0, w.norm().item())   # about up only
        assert w @ TILTED_UP[i] == pytest.approx(np.deg2rad(10.0) * float(TWIST[i, 3:].double() @ TILTED_UP[i]),
                                                 rel=1e-4)
    terms = {"total": torch.tensor(0.0)}
    upright_votes = {**raw, "twist": kept[:, :, None, None].expand(-1, -1, *depth.shape[2:])}
    assert out.loss_terms(terms, upright_votes, enc, x0, batch.mask_object)["twist"] < 1e-6   # tilt not counted
    assert out.loss_terms(terms, raw, enc, x0, batch.mask_object)["twist"] < 1e-6             # nor the votes' tilt
    with_tilt = _rigid_label(setup, vertical_unit_deg=10.0, up=TILTED_UP)[0]
    assert with_tilt.loss_terms(terms, upright_votes, enc, x0, batch.mask_object)["twist"] > 0.1


def test_label_twist_recovers_the_twist_of_a_rigid_label(setup):
    """The twist loss's target: Kabsch on a label made by a known twist gives that twist back."""
    out, enc, batch, depth, x0 = _rigid_label(setup)
    twist = TWIST
    got, ok = out.label_twist(x0, enc, batch.mask_object, depth)
    assert ok.all() and torch.allclose(got, twist, atol=1e-4)
    # and the loss term is zero for a perfect prediction, positive otherwise
    raw = {"depth": depth, "motion": torch.zeros_like(x0[:, 1:]), "twist": twist[:, :, None, None].expand(-1, -1, *depth.shape[2:])}
    terms = {"total": torch.tensor(0.0)}
    assert out.loss_terms(terms, raw, enc, x0, batch.mask_object)["twist"] < 1e-8
    raw["twist"] = raw["twist"] + 0.5
    assert out.loss_terms(terms, raw, enc, x0, batch.mask_object)["twist"] > 0.1


@pytest.mark.parametrize("head", HEADS.names())
def test_rigid_output_without_residual_predicts_a_rigid_field(setup, head):
    from motionfield.geometry import kabsch, transform_points, unproject

    pcfg, fs, norm, b = setup
    m = _model(pcfg, norm, head=head, output="rigid").train()
    assert not m.cfg.rigid.residual
    terms = m(b.train_batch(0, 2, 0, 1, 0, AugmentConfig()), torch.Generator().manual_seed(0))
    terms["total"].backward()
    assert "twist" in terms and terms["twist"] > 0                          # the twist is supervised
    assert m.head.unet.head_out["twist"].weight.grad.abs().sum() > 0          # the votes are trained
    batch = b.batch(np.arange(2))
    field = m.eval().predict(batch, torch.Generator().manual_seed(0)).double().numpy()
    for i in range(2):
        vs, us = np.nonzero(batch.mask_object[i].numpy())
        P0 = unproject(np.stack([us, vs], 1).astype(np.float64), field[i, 0, vs, us], batch.K[i].numpy())
        P1 = P0 + field[i, 1:, vs, us]
        T = kabsch(P0, P1)
        assert np.abs(transform_points(T, P0) - P1).max() < 1e-6                 # exactly one SE(3)
        assert np.abs(P1 - P0).max() > 1e-6                                        # and not trivially zero


@pytest.mark.parametrize("head", HEADS.names())
def test_pooled_twist_starts_at_the_votes_and_learns(setup, head):
    """``rigid.pooled_channels``: a pooled CNN adds its twist to the votes' mean; zero at init, then trained."""
    from dataclasses import replace

    from motionfield.config import ConfigError
    from motionfield.policy.config import RigidConfig

    pcfg, fs, norm, b = setup
    batch = b.batch(np.arange(2))
    plain = _model(pcfg, norm, head=head, output="rigid")
    pooled = _model(pcfg, norm, head=head, output="rigid", rigid=replace(pcfg.rigid, pooled_channels=[8, 16]))
    assert plain.head.pooled is None and pooled.head.pooled is not None
    enc = pooled.encode(batch)
    x = enc.x if head == "gaussian" else torch.cat([enc.x, torch.zeros(2, 4, *enc.x.shape[2:])], 1)
    assert torch.equal(pooled.head.pooled(x), torch.zeros(2, 6))                  # zero-initialised output
    pooled.train()
    opt = torch.optim.SGD(pooled.head.pooled.parameters(), lr=0.1)
    for _ in range(2):
        terms = pooled(b.train_batch(0, 2, 0, 1, 0, AugmentConfig()), torch.Generator().manual_seed(0))
        opt.zero_grad()
        terms["total"].backward()
        assert pooled.head.pooled.out.weight.grad.abs().sum() > 0                 # the twist loss reaches it
        opt.step()
    assert pooled.head.pooled(x).abs().sum() > 0                                  # and it now adds a twist
    with pytest.raises(ConfigError, match="pooled_channels"):
        RigidConfig(pooled_channels=[12])


def test_validation_rotation_error_is_the_angle_between_the_fitted_rotations():
    from motionfield.geometry.batched import unproject_pixels
    from motionfield.policy.train import rotation_errors

    h, w = 10, 12
    K = torch.tensor([[[30.0, 0, 6], [0, 30.0, 5], [0, 0, 1]]], dtype=torch.float64).expand(2, -1, -1)
    z = 0.4 + 0.01 * torch.rand(2, h, w, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    P = unproject_pixels(z, K)
    mask = torch.ones(2, 1, h, w, dtype=torch.float64)
    unit = float(np.deg2rad(1.0))
    lab = torch.cat([z[:, None], rigid_field(torch.tensor([[1.0, 0, 0, 0, 0, 3.0]] * 2, dtype=torch.float64), P,
                                             mask, 1.0, unit)], 1)
    pred = torch.cat([z[:, None], rigid_field(torch.tensor([[0.0, 1, 0, 0, 0, 5.0], [1.0, 0, 0, 0, 0, 3.0]],
                                                           dtype=torch.float64), P, mask, 1.0, unit)], 1)
    up = torch.tensor([[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]], dtype=torch.float64)
    err, label_rot, label_yaw, pred_yaw = rotation_errors(pred, lab, mask[:, 0].bool(), K, up)
    assert torch.allclose(label_rot, torch.tensor([3.0, 3.0], dtype=torch.float64), atol=1e-6)
    assert torch.allclose(err, torch.tensor([2.0, 0.0], dtype=torch.float64), atol=1e-4)   # arccos near 0
    assert torch.allclose(label_yaw, torch.tensor([3.0, -3.0], dtype=torch.float64), atol=1e-6)  # signed about up
    assert torch.allclose(pred_yaw, torch.tensor([5.0, -3.0], dtype=torch.float64), atol=1e-6)


def test_yaw_metrics_on_the_yawing_frames():
    from motionfield.policy.train import yaw_metrics

    lab = torch.tensor([20.0, -10.0, 1.0, 0.5], dtype=torch.float64)
    m = yaw_metrics(lab, torch.tensor([10.0, -5.0, 30.0, -30.0], dtype=torch.float64))    # half, on 2 frames
    assert m["val/yawing_frames"] == 2 and m["val/yaw_gain"] == pytest.approx(0.5)
    assert m["val/yaw_err_deg"] == pytest.approx(7.5)
    assert yaw_metrics(lab, -lab)["val/yaw_gain"] == pytest.approx(-1.0)                  # the wrong way
    assert yaw_metrics(lab[2:], lab[2:]) == {"val/yawing_frames": 0.0}


def test_rotation_log_inverts_the_exponential_up_to_pi():
    from scipy.spatial.transform import Rotation

    from motionfield.geometry.batched import rotation_log

    rng = np.random.default_rng(0)
    axes = rng.normal(size=(6, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.array([0.0, 1e-8, 0.3, 2.5, np.pi - 1e-6, np.pi - 1e-9])
    w = axes * angles[:, None]
    R = torch.from_numpy(Rotation.from_rotvec(w).as_matrix())
    got = rotation_log(R).numpy()
    np.testing.assert_allclose(np.linalg.norm(got, axis=1), angles, atol=1e-5)
    np.testing.assert_allclose(Rotation.from_rotvec(got).as_matrix(), R.numpy(), atol=1e-5)


def test_label_twist_is_taken_about_the_predicted_points_centroid(setup):
    """With a predicted depth that differs from the label's, the recovered twist is the label's rigid motion
    expressed about the prediction's centroid: applied about that centroid it reproduces the label's motion."""
    from scipy.spatial.transform import Rotation

    out, enc, batch, depth, x0 = _rigid_label(setup)
    twist, norm = TWIST, out.norm
    P_label = out._points(depth, enc)
    shifted = depth + 0.8 * enc.mask                                        # the prediction's depth: further away
    got, ok = out.label_twist(x0, enc, batch.mask_object, shifted)
    assert ok.all() and not torch.allclose(got[:, :3], twist[:, :3], atol=1e-3)     # v moves with the centroid
    scale = norm.motion_scale_m
    for i in range(2):
        mk = enc.mask[i, 0].bool().numpy()
        c_pred = out._points(shifted, enc)[i].numpy()[:, mk].mean(1)
        R = Rotation.from_rotvec(got[i, 3:].double().numpy() * out.rotation_unit).as_matrix()
        P = P_label[i].numpy()[:, mk]
        motion = (R - np.eye(3)) @ (P - c_pred[:, None]) + got[i, :3].double().numpy()[:, None] * scale
        np.testing.assert_allclose(motion, x0[i, 1:].double().numpy()[:, mk] * scale, atol=2e-6)


def test_checkpoint_configs_from_before_the_output_option_are_the_field_output(setup):
    from motionfield.config import to_dict
    from motionfield.policy.policy import policy_config_from_dict

    pcfg = setup[0]
    old = {k: v for k, v in to_dict(pcfg).items() if k not in ("output", "rigid")}
    assert policy_config_from_dict(old).output == "field"
    assert policy_config_from_dict(to_dict(pcfg)).output == pcfg.output == "rigid"


def test_yaw_bins_targets_and_readouts():
    """HL-Gauss targets: a distribution over the bins whose mean is the yaw away from the end bins, clamped to the
    range beyond it; the mean readout of those targets' log-probabilities gives their mean back, the mode the
    nearest bin (of tied bins the one nearest 0)."""
    from motionfield.policy.model import YawBins

    yb = YawBins(9, 4.0)                                            # centres -4, -3, ..., 4
    assert torch.allclose(yb.centres, torch.arange(-4.0, 5.0, dtype=torch.float64))
    yaw = torch.tensor([0.0, 1.3, -1.7, 9.0, -9.0])
    p = yb.targets(yaw)
    assert torch.allclose(p.sum(1), torch.ones(5, dtype=torch.float64))
    assert torch.allclose(p[:3] @ yb.centres, yaw[:3].double(), atol=1e-3)     # unbiased away from the ends
    assert p[3].argmax() == 8 and p[4].argmax() == 0 and p[3, 8] > 0.5          # beyond it: the end bins
    logits = p.float().clamp_min(1e-30).log()                     # finite, as a network's
    assert torch.allclose(yb.readout(logits), (p @ yb.centres).float(), atol=1e-5)
    assert torch.equal(yb.readout(logits, mode=True), torch.tensor([0.0, 1.0, -2.0, 4.0, -4.0]))
    entropy = -(p * p.clamp_min(1e-30).log()).sum(1)
    assert torch.allclose(yb.cross_entropy(logits, yaw).double(), entropy, atol=1e-4)   # minimal at the targets
    assert (yb.cross_entropy(logits.roll(1, 1), yaw).double() > entropy + 0.1).all()
    assert torch.equal(yb.readout(torch.zeros(2, 9), mode=True), torch.zeros(2))       # uniform: no turn
    assert yb.readout(torch.tensor([[0.0, 0, 5, 0, 0, 0, 0, 5, 0]]), mode=True) == -2.0  # tie: the one nearer 0


def test_yaw_classes_config_is_checked():
    from motionfield.config import ConfigError
    from motionfield.policy.config import YawClassesConfig

    for bad in ({"bins": 1}, {"bins": 20}, {"range_deg": 0.0}, {"range_deg": 200.0}, {"channels": []},
                {"channels": [12]}, {"weight": -1.0}, {"readout": "median"}):
        with pytest.raises(ConfigError, match="yaw_classes"):
            YawClassesConfig(**bad)
    assert load(["policy.rigid.yaw_classes.bins=21"]).policy.rigid.yaw_classes.bins == 21


def test_a_yaw_classifier_replaces_the_votes_yaw(setup):
    """``rigid.yaw_classes``: the twist's turn about up is the classifier's readout (none at the zero init), the
    votes keep the translation and the tilt, and the twist loss leaves the yaw to the cross-entropy."""
    from motionfield.policy.config import YawClassesConfig

    yc = YawClassesConfig(bins=21, range_deg=60.0, channels=[8], readout="mean")
    out, enc, batch, depth, x0 = _rigid_label(setup, vertical_unit_deg=10.0, up=TILTED_UP, yaw_classes=yc)
    up = TILTED_UP.float()
    votes = {"depth": depth, "twist": TWIST[:, :, None, None].expand(-1, -1, *depth.shape[2:]),
             "yaw_logits": torch.zeros(2, 21)}
    got = out.twist(votes, enc)
    yaw_votes = (TWIST[:, 3:] * up).sum(1)
    assert torch.allclose(got[:, :3], TWIST[:, :3]) and torch.allclose((got[:, 3:] * up).sum(1), torch.zeros(2),
                                                                       atol=1e-6)
    assert torch.allclose(got[:, 3:], TWIST[:, 3:] - yaw_votes[:, None] * up, atol=1e-6)     # the tilt is kept
    # a classifier sure of the label's yaw gives the votes' twist back, and both losses are then small
    sure = out.yaw_bins.targets(yaw_votes).float().clamp_min(1e-30).log()
    votes["yaw_logits"] = sure
    assert torch.allclose(out.twist(votes, enc), TWIST, atol=1e-3)
    terms = out.loss_terms({"total": torch.tensor(0.0)}, votes, enc, x0, batch.mask_object)
    assert terms["twist"] < 1e-6                                    # translation and tilt right, yaw not counted
    wrong = dict(votes, yaw_logits=sure.flip(1))
    wrong_terms = out.loss_terms({"total": torch.tensor(0.0)}, wrong, enc, x0, batch.mask_object)
    assert wrong_terms["twist"] < 1e-6 and wrong_terms["yaw_ce"] > terms["yaw_ce"] + 1.0
    assert wrong_terms["total"] == pytest.approx(float(wrong_terms["twist"] + wrong_terms["yaw_ce"]), rel=1e-5)
    # the mode readout is used at prediction time only
    two = torch.tensor([[0.0] * 19 + [2.0, 2.1], [0.0] * 21])
    votes["yaw_logits"] = two
    mode_out = _rigid_label(setup, vertical_unit_deg=10.0, up=TILTED_UP,
                            yaw_classes=YawClassesConfig(bins=21, range_deg=60.0, channels=[8], readout="mode"))[0]
    yaw = lambda t: (t[:, 3:] * up).sum(1)                                          # noqa: E731
    assert torch.allclose(yaw(mode_out.twist(votes, enc)), yaw(out.twist(votes, enc)))
    assert yaw(mode_out.twist(votes, enc, inference=True))[0] == pytest.approx(6.0)   # 60 deg / 10-deg units
    assert yaw(out.twist(votes, enc, inference=True))[0] < 4.0


@pytest.mark.parametrize("head", HEADS.names())
def test_a_yaw_classifier_learns_the_labels_turn(setup, head):
    """Trained on two frames that turn opposite ways, the classifier's readout takes each frame's sign and most
    of its size (the U-Net's votes cannot supply a yaw: they are replaced)."""
    from dataclasses import replace

    from motionfield.policy.config import YawClassesConfig

    pcfg, fs, norm, b = setup
    yc = YawClassesConfig(bins=15, range_deg=30.0, channels=[8, 16])
    m = _model(pcfg, norm, head=head, output="rigid",
               rigid=replace(pcfg.rigid, vertical_unit_deg=5.0, yaw_classes=yc)).train()
    assert m.head.yaw_cls is not None and m.head.pooled is None
    batch = b.batch(np.array([0, 4]))
    enc = m.encode(batch)
    out = m.head.output
    depth = encode_field(batch.field, enc, norm)[:, :1]
    want = torch.tensor([3.0, -3.0])                                # +-15 deg in 5-deg units
    twist = torch.cat([torch.zeros(2, 3), want[:, None] * enc.up.float()], 1)
    batch.field = decode_field(torch.cat([depth, rigid_field(twist, out._points(depth, enc), enc.mask,
                                                             norm.motion_scale_m, out.to_radians(enc))], 1),
                               enc, norm)
    opt = torch.optim.Adam(m.head.yaw_cls.parameters(), lr=3e-3)
    for step in range(60):
        terms = m(batch, torch.Generator().manual_seed(step))
        opt.zero_grad()
        terms["total"].backward()
        opt.step()
    x = enc.x if head == "gaussian" else torch.cat([enc.x, torch.zeros(2, 4, *enc.x.shape[2:])], 1)
    got = out.yaw_bins.readout(m.head.yaw_cls(x).float())
    assert (got * want > 0).all() and (got.abs() > 0.5 * want.abs()).all(), got


def test_yaw_classes_alone_are_a_loss_and_an_upright_policy_turns_by_the_readout_only(setup):
    """With ``twist_weight: 0`` the cross-entropy is still trained (the twist term is not); with ``tilt: false``
    the twist's rotation is the readout about up, and the twist loss sees the translation only."""
    from motionfield.policy.config import YawClassesConfig

    yc = YawClassesConfig(bins=21, range_deg=60.0, channels=[8], readout="mean")
    out, enc, batch, depth, x0 = _rigid_label(setup, vertical_unit_deg=10.0, up=TILTED_UP, tilt=False,
                                             twist_weight=0.0, yaw_classes=yc)
    up = TILTED_UP.float()
    logits = torch.randn(2, 21, generator=torch.Generator().manual_seed(0))
    raw = {"depth": depth, "twist": TWIST[:, :, None, None].expand(-1, -1, *depth.shape[2:]), "yaw_logits": logits}
    got = out.twist(raw, enc)
    assert torch.allclose(got[:, :3], TWIST[:, :3])
    assert torch.allclose(got[:, 3:], out.yaw_bins.readout(logits)[:, None] * up, atol=1e-6)   # no tilt left
    terms = out.loss_terms({"total": torch.tensor(1.0)}, raw, enc, x0, batch.mask_object)
    assert terms["yaw_ce"] > 0 and terms["twist"] < 1e-6                 # translation right, rotation not counted
    assert terms["total"] == pytest.approx(1.0 + float(terms["yaw_ce"]), rel=1e-6)   # twist weighted 0
    off = _rigid_label(setup, vertical_unit_deg=10.0, up=TILTED_UP, tilt=False, twist_weight=0.0,
                       yaw_classes=YawClassesConfig(bins=21, channels=[8], weight=0.0))[0]
    assert set(off.loss_terms({"total": torch.tensor(1.0)}, raw, enc, x0, batch.mask_object)) == {"total"}


@pytest.mark.parametrize("head", HEADS.names())
def test_predictions_use_the_configured_yaw_readout(setup, head):
    """``Policy.predict``'s field turns by the mode's bin (``readout: mode``), not by the mean the loss uses."""
    from dataclasses import replace

    from motionfield.policy.config import YawClassesConfig
    from motionfield.policy.train import rotation_errors

    pcfg, fs, norm, b = setup
    batch = b.batch(np.arange(2))
    yaws = {}
    for readout in ("mode", "mean"):
        yc = YawClassesConfig(bins=7, range_deg=30.0, channels=[8], readout=readout)
        m = _model(pcfg, norm, head=head, output="rigid",
                   rigid=replace(pcfg.rigid, vertical_unit_deg=5.0, tilt=False, yaw_classes=yc))
        with torch.no_grad():                             # logits independent of the input: bins at -30 .. 30 deg
            m.head.yaw_cls.out.weight.zero_()
            m.head.yaw_cls.out.bias.copy_(torch.tensor([0.0, 0, 0, 0, 0, 2.0, 2.5]))
        field = m.predict(batch, torch.Generator().manual_seed(0))
        yaws[readout] = rotation_errors(field, field, batch.mask_object, batch.K, batch.up)[3]
    assert torch.allclose(yaws["mode"], torch.full((2,), 30.0, dtype=torch.float64), atol=1e-3)
    assert (yaws["mean"] < 25.0).all() and (yaws["mean"] > 10.0).all()
