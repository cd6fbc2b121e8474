import numpy as np
import pytest

from dataclasses import replace

from motionfield.geometry import project, unproject
from motionfield.policy.config import VIEW_NAMES, AugmentConfig, NormConfig, PolicyConfig
from motionfield.policy.data import (VIEWS, FrameBatcher, Normalizer, augment_frame, build_frameset,
                                     crop_observation, jitter_color, occlude_mask, positions_to_indices,
                                     split_by_episode, step_positions, view_box)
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
