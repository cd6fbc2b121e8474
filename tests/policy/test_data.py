import numpy as np
import pytest

from dataclasses import replace

from motionfield.geometry import project, unproject
from motionfield.policy.config import VIEW_NAMES, AugmentConfig, NormConfig, PolicyConfig
from motionfield.policy.data import (VIEWS, FrameBatcher, Normalizer, augment_frame, augment_rng, build_frameset,
                                     crop_observation, intrinsics_channels, jitter_color, occlude_mask,
                                     positions_to_indices, split_by_episode, step_positions, view_box)
from tests.policy import fake

CFG = PolicyConfig(height=24, width=32, model=replace(PolicyConfig().model, channel_mults=[1, 2, 4]))


@pytest.fixture(scope="module")
def videos():
    return [fake.make_video(f"ep{i}", i, frames=6) for i in range(4)]


def test_view_names_match_registry():
    assert sorted(VIEW_NAMES) == sorted(VIEWS)


@pytest.mark.parametrize("view", VIEW_NAMES)
def test_views_keep_geometry(videos, view):
    lv = videos[0]
    cfg = replace(CFG, view=view)
    box = view_box(cfg, lv.mask_object[0], lv.mask_target[0])
    x0, y0, x1, y1 = box
    if view == "full":
        assert box == (0, 0, fake.W, fake.H)
    else:  # holds both masks, the policy's aspect ratio
        vs, us = np.nonzero(lv.mask_object[0] | lv.mask_target[0])
        assert x0 <= us.min() and us.max() < x1 and y0 <= vs.min() and vs.max() < y1
        assert abs((x1 - x0) / (y1 - y0) - 32 / 24) < 0.05
    small = crop_observation(lv.rgb[0], lv.depth[0], lv.mask_object[0], lv.mask_target[0], lv.K, box, (24, 32))
    assert small["rgb"].shape == (24, 32, 3) and small["rgb"].dtype == np.uint8
    assert small["depth"].dtype == np.float32 and small["mask_object"].dtype == bool
    # A 3D point lands on the view pixel at its position in the box (pixel-centre convention), and the object's
    # mask pixels in the view unproject (with the view's K and depth) onto the object plane inside the square.
    uv = np.array([30.0, 25.0])
    P = unproject(uv, 0.5, lv.K)
    expect = ((uv - [x0, y0] + 0.5) * [32 / (x1 - x0), 24 / (y1 - y0)]) - 0.5
    np.testing.assert_allclose(project(P, small["K"]), expect, atol=1e-9)
    vs, us = np.nonzero(small["mask_object"] & (small["depth"] > 0))
    pts = unproject(np.stack([us, vs], -1).astype(float), small["depth"][vs, us], small["K"])
    centre = unproject(np.argwhere(lv.mask_object[0]).mean(0)[::-1], fake.Z_OBJ, lv.K)
    assert np.abs(pts[:, :2] - centre[:2]).max() < fake.HALF * 1.25


def test_frameset_and_split(videos):
    tr, va = split_by_episode([v.name for v in videos], 0.25, seed=0)
    assert len(va) == 1 and sorted(tr + va) == sorted(v.name for v in videos)
    assert split_by_episode([v.name for v in videos], 0.25, seed=0) == (tr, va)
    assert split_by_episode(["a"], 0.5, 0) == (["a"], [])
    assert split_by_episode(["a", "b"], 0.0, 0) == (["a", "b"], [])
    fs = build_frameset(videos, CFG)
    assert len(fs) == 24 and fs.field.shape == (24, 4, 24, 32) and fs.K.shape == (24, 3, 3)
    assert fs.box.shape == (24, 4)
    assert np.allclose(fs.up, [0.0, 0.0, 1.0])        # identity T_bc: the optical axis is up
    from motionfield.geometry import make_T, so3_exp

    R = so3_exp(np.array([0.9, -0.2, 0.4]))            # a camera turned in the world: up = R_bc^T z
    tilted = build_frameset([replace(v, T_bc=make_T(R, np.array([0.1, 0.2, 0.3]))) for v in videos], CFG)
    assert np.allclose(tilted.up, R.T @ np.array([0.0, 0.0, 1.0]))
    assert not (fs.field * ~fs.valid[:, None]).any()  # zero off the labels
    assert (fs.valid <= fs.mask_object).all()
    assert len(build_frameset(videos, replace(CFG, train=replace(CFG.train, min_valid_pixels=10_000)))) == 0


def test_normalizer_roundtrip(videos):
    fs = build_frameset(videos, CFG)
    n = Normalizer.fit(fs, NormConfig())
    assert n.depth_offset_m == pytest.approx(fake.Z_OBJ)
    assert n.motion_scale_m > NormConfig().min_motion_scale_m
    assert Normalizer.from_dict(n.to_dict()) == n


def test_stateless_sampling_covers_each_epoch():
    n, B = 10, 4
    pos = np.concatenate([step_positions(s, B, r, 2) for s in range(5) for r in range(2)])
    np.testing.assert_array_equal(np.sort(pos), np.arange(40))
    idx = positions_to_indices(np.arange(20), n, seed=3)
    assert sorted(idx[:10]) == list(range(10)) and sorted(idx[10:]) == list(range(10))
    assert not np.array_equal(idx[:10], idx[10:])
    np.testing.assert_array_equal(idx, positions_to_indices(np.arange(20), n, seed=3))


def test_occlusion_is_a_bounded_subset():
    cfg = AugmentConfig(occluders=[3, 3], occluder_size=[0.3, 0.6], max_drop_frac=0.3)
    mask = np.zeros((40, 50), bool)
    mask[10:30, 15:40] = True
    for s in range(20):
        out = occlude_mask(mask, np.random.default_rng(s), cfg)
        assert (out <= mask).all() and out.sum() >= 0.7 * mask.sum()
    assert any(occlude_mask(mask, np.random.default_rng(s), cfg).sum() < mask.sum() for s in range(5))


def test_augment_switches(videos):
    lv = videos[0]
    rgb, mo, mt = lv.rgb[0], lv.mask_object[0], lv.mask_target[0]
    off = AugmentConfig(mask=False, brightness=0.0, hue_deg=0.0)
    r2, mo2, mt2 = augment_frame(rgb, mo, mt, np.random.default_rng(0), off)
    assert (r2 == rgb).all() and (mo2 == mo).all() and (mt2 == mt).all()
    on = AugmentConfig(mask_prob=1.0, edge_prob=0.0)
    changed = [augment_frame(rgb, mo, mt, np.random.default_rng(s), on)[1].sum() < mo.sum() for s in range(5)]
    assert any(changed)
    j = jitter_color(rgb, np.random.default_rng(1), AugmentConfig(brightness=0.3, hue_deg=20))
    assert j.shape == rgb.shape and j.dtype == np.uint8 and not (j == rgb).all()


def test_train_batches_are_reproducible(videos):
    fs = build_frameset(videos, CFG)
    b = FrameBatcher(fs, "full", 36.0)
    x1 = b.train_batch(7, 4, 0, 1, 0, AugmentConfig())
    x2 = b.train_batch(7, 4, 0, 1, 0, AugmentConfig())
    for k in ("rgb", "depth", "mask_object", "loss_mask", "field", "imap"):
        assert (getattr(x1, k) == getattr(x2, k)).all()
    assert x1.imap.shape == (4, 4, 24, 32) and x1.rgb.shape == (4, 3, 24, 32)
    assert (x1.loss_mask <= x1.mask_object).all()


def _true_horizon_motion(lv, t: int, horizon: int, field: np.ndarray, valid: np.ndarray):
    """The fake video's exact motion from frame t over ``horizon`` labels (the product of its true motions; the
    chain stops at the video's end) of the pixels ``valid`` (H,W) at the depth of ``field`` (4,H,W): vs, us and
    the motion (N,3)."""
    from motionfield.geometry import transform_points

    T = np.eye(4)
    for j in range(t, min(t + horizon, len(lv))):
        T = lv.T_gt[j] @ T
    vs, us = np.nonzero(valid)
    P0 = unproject(np.stack([us, vs], -1).astype(float), field[0, vs, us].astype(float), lv.K)
    return vs, us, transform_points(T, P0) - P0


def test_horizon_labels_compose_the_rigid_motions_of_consecutive_frames():
    from motionfield.policy.data import horizon_labels

    lv = fake.make_video("chain", 3, frames=6, hole_frac=0.0)
    field, valid = horizon_labels(lv, stride=1, horizon=3)
    assert field.shape == lv.field.shape and valid.shape == lv.valid.shape
    for t in range(len(lv)):
        m = valid[t]
        assert m.sum() > 0.8 * lv.valid[t].sum()  # only tracks that leave the square's next mask are dropped
        vs, us, motion = _true_horizon_motion(lv, t, 3, field[t], m)
        np.testing.assert_allclose(field[t, 1:, vs, us], motion, atol=1.5e-3)
        np.testing.assert_array_equal(field[t, 0][m], lv.field[t, 0][m])
        assert not field[t][:, ~m].any()
    f1, v1 = horizon_labels(lv, stride=1, horizon=1)
    assert f1 is lv.field and v1 is lv.valid


def test_composed_labels_drop_tracks_that_leave_the_next_label():
    from motionfield.policy.data import compose_fields

    K = np.array([[10.0, 0, 3.5], [0, 10.0, 2.5], [0, 0, 1]])
    fields = np.zeros((2, 4, 6, 8), np.float32)
    valid = np.zeros((2, 6, 8), bool)
    valid[0, 2, 1:4] = True                    # three pixels move one pixel right (0.05 m at z = 0.5)
    fields[0, 0, 2, 1:4], fields[0, 1, 2, 1:4] = 0.5, 0.05
    valid[1, 2, 2:4] = True                    # the next label only knows two of their landing pixels
    fields[1, 1, 2, 2:4] = 0.05
    f, v = compose_fields(fields, valid, K)
    assert v[2].tolist() == [False, True, True, False, False, False, False, False]
    np.testing.assert_allclose(f[1, 2, 1:3], 0.10, atol=1e-6)
    assert f[0, 2, 1] == 0.5 and not f[:, 2, 3].any()


def test_frameset_uses_the_horizon(videos):
    fs1 = build_frameset(videos[:1], replace(CFG, horizon=1))
    fs3 = build_frameset(videos[:1], replace(CFG, horizon=3))
    assert len(fs3) == len(fs1)
    m = fs1.valid[0] & fs3.valid[0]
    r = np.linalg.norm(fs3.field[0, 1:, m], axis=1).mean() / np.linalg.norm(fs1.field[0, 1:, m], axis=1).mean()
    assert 2.0 < r < 3.0  # three decelerating steps of the fake's approach


def test_mirror_is_the_scene_reflected_in_the_cameras_vertical_plane(videos):
    from motionfield.geometry import make_T, so3_exp
    from motionfield.geometry.batched import rotation_log, unproject_pixels, weighted_kabsch
    from motionfield.policy.data import intrinsics_channels, make_batch, mirror_frames

    # A label that turns the object about the camera's y axis (the vertical of a camera without roll) and moves it
    # sideways: in the mirrored frames every point unprojects at (-x, y, z), the turn goes the other way and the
    # sideways motion is negated; mirroring twice gives the frames back; unselected frames are untouched.
    fs = build_frameset(videos, CFG)
    idx = np.arange(4)
    R = so3_exp(np.array([0.0, 0.3, 0.0]))
    field = fs.field[idx].copy()
    for j in idx:
        z = fs.depth[j]
        P = unproject_pixels(torch_t(z[None]), torch_t(fs.K[j][None]))[0].numpy().reshape(3, -1)
        c = P.mean(1, keepdims=True)
        M = (R @ (P - c) + c - P + np.array([[0.02], [0.0], [0.0]])).reshape(3, *z.shape)
        field[j, 0], field[j, 1:] = z, M
    valid = np.ones_like(fs.valid[idx])
    sel = np.array([True, True, True, False])
    args = (fs.rgb[idx], fs.depth[idx], fs.mask_object[idx], fs.mask_target[idx], field, valid, fs.K[idx],
            np.tile([0.28, -0.6, -0.75], (4, 1)))
    out = mirror_frames(sel, *args)
    back = mirror_frames(sel, *out)
    for a, b in zip(args, back):
        np.testing.assert_allclose(a, b, atol=1e-12)
    for a, b in zip(args, out):
        np.testing.assert_array_equal(a[~sel], b[~sel])
    rgb, depth, mo, mt, fld, val, K, up = out
    assert (mo[0] == fs.mask_object[0][:, ::-1]).all() and np.allclose(up[0], [-0.28, -0.6, -0.75])
    P0 = unproject_pixels(torch_t(fs.depth[:1]), torch_t(fs.K[:1]))[0].numpy()
    P1 = unproject_pixels(torch_t(depth[:1]), torch_t(K[:1]))[0].numpy()[:, :, ::-1]
    np.testing.assert_allclose(P1, P0 * np.array([-1.0, 1.0, 1.0])[:, None, None], atol=1e-9)

    def twist(d, f, k):
        P = unproject_pixels(torch_t(d), torch_t(k)).reshape(len(d), 3, -1).transpose(1, 2)
        Rf, t = weighted_kabsch(P, P + torch_t(f[:, 1:]).reshape(len(d), 3, -1).transpose(1, 2),
                                torch_t(np.ones(P.shape[:2])))
        return rotation_log(Rf).numpy(), (P.mean(1) @ (Rf - torch_t(np.eye(3))).transpose(1, 2)
                                          ).numpy() + t.numpy()

    w0, v0 = twist(field[:1, 0], field[:1], fs.K[:1])
    w1, v1 = twist(fld[:1, 0], fld[:1], K[:1])
    np.testing.assert_allclose(w0[0], [0.0, 0.3, 0.0], atol=1e-6)
    np.testing.assert_allclose(w1[0], [0.0, -0.3, 0.0], atol=1e-6)
    np.testing.assert_allclose(v1[0], v0[0] * [-1.0, 1.0, 1.0], atol=1e-6)
    from motionfield.policy.train import rotation_errors   # the turn about the (mirrored) vertical flips too

    f0, f1 = torch_t(field[:1]), torch_t(fld[:1])
    y0 = rotation_errors(f0, f0, torch_t(valid[:1]).bool(), torch_t(fs.K[:1]), torch_t(args[7][:1]))[2]
    y1 = rotation_errors(f1, f1, torch_t(val[:1]).bool(), torch_t(K[:1]), torch_t(up[:1]))[2]
    assert abs(float(y0[0])) > 5.0
    np.testing.assert_allclose(y1.numpy(), -y0.numpy(), atol=1e-6)
    imap = intrinsics_channels(K, fs.hw, "full", 36.0)
    assert make_batch(rgb, depth, mo, mt, imap, K, up, fld, val).rgb.shape == (4, 3, 24, 32)


def test_mirror_prob_draws_nothing_when_off_and_mirrors_when_on(videos):
    fs = build_frameset(videos, CFG)
    b = FrameBatcher(fs, "full", 36.0)
    # Off: each frame is exactly augment_frame on its own generator (the mirror's draw comes last on that
    # generator, so the batches of the default are those of the code before the option).
    cfg = AugmentConfig(mask_prob=1.0, mirror_prob=0.0)
    off = b.train_batch(3, 4, 0, 1, 0, cfg)
    pos = step_positions(3, 4, 0, 1)
    idx = positions_to_indices(pos, len(fs), 0)
    for j, (p, i) in enumerate(zip(pos, idx)):
        rng = augment_rng(0, p)
        rgb, mo, mt = augment_frame(fs.rgb[i], fs.mask_object[i], fs.mask_target[i], rng, cfg)
        assert (off.mask_object[j].numpy() == mo).all()
        np.testing.assert_allclose(off.rgb[j].numpy(), rgb.transpose(2, 0, 1) / 255.0, atol=1e-6)
    on = b.train_batch(3, 4, 0, 1, 0, AugmentConfig(mask=False, brightness=0.0, hue_deg=0.0, mirror_prob=1.0))
    plain = b.train_batch(3, 4, 0, 1, 0, AugmentConfig(mask=False, brightness=0.0, hue_deg=0.0))
    for k in ("mask_object", "mask_target", "depth", "loss_mask", "rgb"):
        assert (getattr(on, k) == getattr(plain, k).flip(-1)).all(), k
    assert (on.field[:, 1] == -plain.field[:, 1].flip(-1)).all()
    assert (on.field[:, [0, 2, 3]] == plain.field[:, [0, 2, 3]].flip(-1)).all()
    assert (on.K[:, 0, 2] == CFG.width - 1 - plain.K[:, 0, 2]).all()
    assert (on.up[:, 0] == -plain.up[:, 0]).all() and (on.up[:, 1:] == plain.up[:, 1:]).all()
    assert not (on.imap == plain.imap).all()                       # the map follows the mirrored K
    np.testing.assert_allclose(on.imap.numpy(), intrinsics_channels(on.K.numpy(), fs.hw, "full", 36.0))
    with pytest.raises(ValueError, match="mirror_prob"):
        AugmentConfig(mirror_prob=1.5)


def torch_t(a):
    import torch

    return torch.as_tensor(np.asarray(a, np.float64))


def test_tasks_with_a_handedness_are_never_mirrored():
    on = replace(CFG, augment=AugmentConfig(mirror_prob=0.5))
    assert replace(on, task="rotate").train_augment().mirror_prob == 0.5
    assert replace(on, task="wrench").train_augment().mirror_prob == 0.0
    assert replace(on, task="wrench").augment.mirror_prob == 0.5


def test_turn_oversample_repeats_the_frames_that_turn(videos):
    from motionfield.policy.train import label_yaw_deg, turn_repeats

    fs = build_frameset(videos, CFG)
    yaw = label_yaw_deg(fs)
    first = np.nonzero(fs.frame == 0)[0]                  # 5 composed spans of 0.05 rad about the optical axis
    np.testing.assert_allclose(yaw[first], np.degrees(0.05 * CFG.horizon), atol=0.5)   # composed, cropped
    still = fs.frame % 2 == 1                             # these frames now translate only
    fs.field[still, 1:] = 0.0
    fs.field[still, 1] = 0.01 * fs.valid[still]
    assert np.abs(label_yaw_deg(fs)[still]).max() < 1e-6
    assert turn_repeats(fs, 1) is None
    reps = turn_repeats(fs, 3)
    np.testing.assert_array_equal(reps, np.where(still, 1, 3))
    b = FrameBatcher(fs, "full", 36.0, reps)
    n = int(reps.sum())
    epoch = b.epoch[positions_to_indices(np.arange(n), n, seed=0)]
    np.testing.assert_array_equal(np.bincount(epoch, minlength=len(fs)), reps)
    x = b.train_batch(2, 4, 0, 1, 0, AugmentConfig(mask=False, brightness=0.0, hue_deg=0.0))
    np.testing.assert_array_equal(x.field.numpy(), fs.field[epoch[8:12]])
    with pytest.raises(ValueError, match="turn_oversample"):
        replace(CFG.train, turn_oversample=0)


def test_labels_open_lazily_and_frame_one_video_at_a_time(tmp_path, monkeypatch):
    from motionfield.label import dataset as D

    folder = fake.write_dataset(tmp_path, videos=3, frames=6)
    reads = []
    real = D.read_video_labels
    monkeypatch.setattr(D, "read_video_labels", lambda p: reads.append(p) or real(p))
    man, videos = D.open_labels(folder)
    assert videos.names == man["videos"] and len(videos) == 3 and reads == []   # nothing read to open or split
    fs = build_frameset(videos, CFG)
    assert len(reads) == 3 and fs.names == man["videos"]                      # each video read once
    eager = build_frameset([real(folder / f"{n}.npz") for n in man["videos"]], CFG)
    np.testing.assert_array_equal(fs.field, eager.field)
    assert videos[1:].names == man["videos"][1:]
    (folder / f"{man['videos'][1]}.npz").unlink()
    with pytest.raises(D.LabelFormatError, match=f"{man['videos'][1]}.npz: labeled video file does not exist"):
        D.open_labels(folder)                                                  # up front, naming the file


def test_composed_labels_snap_to_the_nearest_labeled_pixel_of_a_sparse_label():
    from motionfield.policy.data import compose_fields

    # a translation of one pixel right per label (0.05 m at z = 0.5, f = 10), labeled on a checkerboard: the
    # direct method's sparse tracks. Exact landing pixels lose half the tracks at each hop; snapping keeps them.
    K = np.array([[10.0, 0, 7.5], [0, 10.0, 5.5], [0, 0, 1]])
    J, H, W = 3, 12, 16
    v, u = np.mgrid[0:H, 0:W]
    valid = np.stack([((u + v) % 2 == 0) & (u >= 2) & (u < 12) & (v >= 2) & (v < 10)] * J)   # 40 pixels each
    fields = np.zeros((J, 4, H, W), np.float32)
    fields[:, 0], fields[:, 1] = 0.5, 0.05
    fields *= valid[:, None]
    f0, v0 = compose_fields(fields, valid, K)
    f1, v1 = compose_fields(fields, valid, K, snap_px=1.0)
    assert v0.sum() == 0                        # every hop lands on an unlabeled pixel
    assert v1.sum() == 32 and (v1 <= valid[0]).all()   # all but the starts within 2 px of the right edge
    np.testing.assert_allclose(f1[1][v1], 0.15, atol=1e-6)          # three hops of one pixel, exactly
    np.testing.assert_allclose(f1[2:][:, v1], 0.0, atol=1e-6)
    # the snap does not bridge a gap wider than its radius: the starts at u = 10, 11 land 1.4-2 px past the
    # label's last column at the second hop, dropped at 1 px, kept at 2 px
    assert not v1[:, 10:].any() and compose_fields(fields, valid, K, snap_px=2.0)[1][:, 10:].any()


def test_horizon_snap_is_a_config_option():
    from motionfield.config import ConfigError

    with pytest.raises(ConfigError, match="horizon_snap_px"):
        replace(CFG, horizon_snap_px=-1.0)


def test_horizon_labels_snap_like_compose_fields_on_each_chain():
    from motionfield.policy.data import compose_fields, horizon_labels

    lv = fake.make_video("snap", 3, frames=5, hole_frac=0.5)    # sparse labels: half the mask
    field, valid = horizon_labels(lv, stride=1, horizon=3, snap_px=2.0)
    for t in range(len(lv)):
        chain = list(range(t, min(t + 3, len(lv))))
        f, v = compose_fields(lv.field[chain], lv.valid[chain], lv.K, snap_px=2.0)
        np.testing.assert_array_equal(valid[t], v)
        np.testing.assert_array_equal(field[t], f)
    assert valid[0].sum() >= horizon_labels(lv, stride=1, horizon=3)[1][0].sum()


def test_rigid_composition_is_the_product_of_the_labels_rigid_motions():
    from motionfield.policy.data import horizon_labels

    for sparse in (False, True):                             # dense labels, and sparse ones (half the mask)
        lv = fake.make_video("rigid", 3, frames=6, hole_frac=0.0)
        if sparse:
            v, u = np.mgrid[0:lv.valid.shape[1], 0:lv.valid.shape[2]]
            lv.valid &= ((u + v) % 2 == 0)[None]
            lv.field *= lv.valid[:, None]
        field, valid = horizon_labels(lv, stride=1, horizon=3, compose="rigid")
        for t in range(len(lv)):
            own = lv.valid[t] & (lv.field[t, 0] > 0)
            np.testing.assert_array_equal(valid[t], own)     # every labeled pixel of the first label, none dropped
            vs, us, motion = _true_horizon_motion(lv, t, 3, field[t], own)
            np.testing.assert_allclose(field[t, 1:, vs, us], motion, atol=1e-5)
            assert not field[t][:, ~own].any()


def test_lever_composition_is_exact_on_a_rigid_objects_exact_labels():
    from motionfield.policy.data import horizon_labels

    lv = fake.make_video("lever", 3, frames=6, hole_frac=0.0)
    errs = {}
    for compose in ("chain", "lever"):
        field, valid = horizon_labels(lv, stride=1, horizon=3, compose=compose)
        err = 0.0
        for t in range(len(lv)):
            assert valid[t].sum() > 0.8 * lv.valid[t].sum()
            vs, us, motion = _true_horizon_motion(lv, t, 3, field[t], valid[t])
            err = max(err, float(np.abs(field[t, 1:, vs, us] - motion).max()))
        errs[compose] = err
    assert errs["lever"] < 1e-6 and errs["chain"] > 1e-5   # the chain moves each point as its landing pixel's


def test_lever_composition_moves_a_point_off_the_surface_by_its_own_motion():
    """Label 0 moves a patch 5 cm away from the camera, so its points land 5 cm behind the surface label 1 sees at
    their pixels; label 1 tilts the object about a horizontal axis. The chain moves each point as that surface
    point; the lever composition as the point itself."""
    from motionfield.geometry import transform_points
    from motionfield.policy.data import compose_fields, label_rigid_motion
    from scipy.spatial.transform import Rotation

    K = np.array([[100.0, 0, 8.0], [0, 100.0, 8.0], [0, 0, 1]])
    fields = np.zeros((2, 4, 16, 16), np.float32)
    valid = np.zeros((2, 16, 16), bool)
    vs, us = (g.ravel() for g in np.mgrid[6:11, 6:11])
    valid[:, vs, us] = True
    fields[:, 0, vs, us] = 0.5
    fields[0, 3, vs, us] = 0.05
    T1 = np.eye(4)
    T1[:3, :3] = Rotation.from_rotvec([0.1, 0.0, 0.0]).as_matrix()
    T1[:3, 3] = np.array([0.0, 0.0, 0.55]) - T1[:3, :3] @ [0.0, 0.0, 0.55]    # about a point 5 cm behind
    X = unproject(np.stack([us, vs], -1).astype(float), 0.5, K)
    fields[1, 1:, vs, us] = transform_points(T1, X) - X
    P1 = X + [0.0, 0.0, 0.05]                                   # where label 0 takes the patch's points
    assert (np.rint(project(P1, K)) == np.stack([us, vs], -1)).all()    # ... onto the same pixels
    expect = transform_points(T1, P1) - X
    motions = [label_rigid_motion(fields[j], valid[j], K) for j in range(2)]
    lever, v_lever = compose_fields(fields, valid, K, motions=motions)
    chain, v_chain = compose_fields(fields, valid, K)
    assert v_lever[vs, us].all() and v_chain[vs, us].all()
    np.testing.assert_allclose(lever[1:, vs, us].T, expect, atol=1e-6)
    assert np.abs(chain[1:, vs, us].T - expect).max() > 4e-3          # 5 cm lever arm x 0.1 rad


def test_rigid_composition_drops_a_frame_whose_horizon_has_an_unlabeled_label():
    from motionfield.policy.data import compose_rigid, horizon_labels

    lv = fake.make_video("rigid_gap", 3, frames=5, hole_frac=0.0)
    fields, valid = lv.field[:3].copy(), lv.valid[:3].copy()
    assert compose_rigid(fields, valid, lv.K)[1].any()
    vs, us = np.nonzero(valid[1])
    row = vs == vs[0]
    assert row.sum() >= 3
    for keep in (slice(0, 2), row):                          # two labeled pixels; one image row at one depth
        valid[1] = False
        valid[1, vs[keep], us[keep]] = True
        fields[1, 0, vs[keep], us[keep]] = 0.5               # collinear points: the rotation is undetermined
        f, v = compose_rigid(fields, valid, lv.K)
        assert not v.any() and not f.any()
    with pytest.raises(ValueError, match="horizon composition 'spline'"):
        horizon_labels(lv, stride=1, horizon=3, compose="spline")


def test_horizon_compose_is_a_config_option(videos, monkeypatch):
    import motionfield.policy.data as data
    from motionfield.config import ConfigError

    with pytest.raises(ConfigError, match="horizon_compose"):
        replace(CFG, horizon_compose="spline")
    calls = []
    compose_rigid = data.compose_rigid
    monkeypatch.setattr(data, "compose_rigid", lambda *a: calls.append(1) or compose_rigid(*a))
    chain = build_frameset(videos[:1], replace(CFG, horizon=3))
    assert not calls
    rigid = build_frameset(videos[:1], replace(CFG, horizon=3, horizon_compose="rigid"))
    assert len(calls) == len(videos[0]) and len(rigid) == len(chain)
    assert not np.array_equal(rigid.field, chain.field)
    lever = build_frameset(videos[:1], replace(CFG, horizon=3, horizon_compose="lever"))
    assert len(calls) == len(videos[0]) and len(lever) == len(chain)
    assert not np.array_equal(lever.field, chain.field)
