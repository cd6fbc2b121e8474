import numpy as np
import pytest

from motionfield.estimator import augment as A
from motionfield.estimator.config import TRANSFORM_FIELDS, AugmentConfig
from motionfield.estimator.data import EstimatorDataset


def _aug():
    return A.Augmenter(AugmentConfig())


@pytest.mark.parametrize("name", TRANSFORM_FIELDS)
def test_each_transform_keeps_shapes_is_seeded_and_stays_on_the_object(name, sample):
    aug = _aug()
    a = aug.apply_only(sample, name, np.random.default_rng(5)).observation()
    b = aug.apply_only(sample, name, np.random.default_rng(5)).observation()
    clean = aug.state(sample).observation()
    for k in clean:
        assert a[k].shape == clean[k].shape and a[k].dtype == clean[k].dtype, k
        np.testing.assert_array_equal(a[k], b[k])
        assert np.isfinite(a[k].astype(float)).all(), k
    off = ~sample["mask"]
    assert not a["depth"][off].any() and not a["flow"][:, off].any() and not a["valid"][off].any()
    assert not (a["mask"] & off).any()                     # the input mask is a subset of the object
    assert (a["depth"] >= 0).all()


@pytest.mark.parametrize("name", TRANSFORM_FIELDS)
def test_each_transform_changes_something(name, sample):
    aug = _aug()
    clean = aug.state(sample).observation()
    changed = False
    for seed in range(6):
        o = aug.apply_only(sample, name, np.random.default_rng(seed)).observation()
        changed |= any(not np.array_equal(o[k], clean[k]) for k in clean)
    assert changed, name


def test_clean_observation_is_the_exact_geometry(sample):
    o = _aug().state(sample).observation()
    m = sample["mask"]
    assert o["valid"].sum() == m.sum()
    np.testing.assert_allclose(o["flow"][2][m], (sample["depth1"] - sample["depth0"])[m], atol=1e-7)
    np.testing.assert_array_equal(o["flow"][:2], sample["flow"])


def test_holes_invalidate_tracks_and_dz_uses_noisy_depths(sample):
    aug = _aug()
    s = aug.state(sample)
    s.depth0[10, :] = 0.0
    s.depth1[:, 5] = 0.0
    s.depth1[12, 12] += 0.01
    o = s.observation()
    assert not o["valid"][10].any() and not o["valid"][:, 5].any()
    if o["valid"][12, 12]:
        assert o["flow"][2, 12, 12] == pytest.approx(s.depth1[12, 12] - s.depth0[12, 12])


def test_white_noise_sigma_and_native_pixel_scaling(sample):
    cfg = AugmentConfig()
    cfg.depth_white.log_scale = [1.0, 1.0]
    cfg.flow_xy_white.log_scale = [1.0, 1.0]
    aug = A.Augmenter(cfg)
    s0 = aug.state(sample)
    s = aug.apply_only(sample, "depth_white", np.random.default_rng(0))
    m = sample["mask"]
    assert np.std((s.depth0 - s0.depth0)[m]) == pytest.approx(cfg.depth_white.sigma_m, rel=0.15)
    s = aug.apply_only(sample, "flow_xy_white", np.random.default_rng(0))
    # 1 native px = fx_model / native_focal_px model px
    expect = sample["K"][0, 0] / cfg.native_focal_px * cfg.flow_xy_white.sigma_px
    assert np.std(s.flow - s0.flow) == pytest.approx(expect, rel=0.1)


def test_mask_iterations_drop_the_configured_area(sample):
    cfg = AugmentConfig()
    c = cfg.depth_mask_iter
    c.iters, c.area, c.p_zero = [1, 1], [0.1, 0.1], 1.0
    s = A.Augmenter(cfg).apply_only(sample, "depth_mask_iter", np.random.default_rng(0))
    m = sample["mask"]
    assert (s.depth0[m] == 0).sum() == round(0.1 * m.sum())
    c.p_zero = 0.0
    s = A.Augmenter(cfg).apply_only(sample, "depth_mask_iter", np.random.default_rng(0))
    shift = np.abs(s.depth0 - sample["depth0"])[m]
    n = (shift > 1e-6).sum()
    assert n == round(0.1 * m.sum()) and shift.max() <= c.shift_m[1] + 1e-6 and shift[shift > 1e-6].min() >= c.shift_m[0] - 1e-6


def test_boundary_band_is_only_the_edge(sample):
    s = A.Augmenter(AugmentConfig()).apply_only(sample, "depth_boundary", np.random.default_rng(0))
    m = sample["mask"]
    holes = m & (s.depth0 == 0)
    assert holes.any()
    from scipy import ndimage

    interior = ndimage.binary_erosion(m, iterations=int(np.ceil(4 * sample["K"][0, 0] / 560.0)) + 1)
    assert not (holes & interior).any()


def test_track_dropout_and_subset_mask(sample):
    cfg = AugmentConfig()
    cfg.track_dropout.keep_frac = [0.1, 0.1]
    s = A.Augmenter(cfg).apply_only(sample, "track_dropout", np.random.default_rng(0))
    n = sample["mask"].sum()
    assert s.valid.sum() == max(cfg.track_dropout.min_tracks, round(0.1 * n))
    cfg.subset_mask.keep_frac = [0.5, 0.5]
    for seed in range(4):  # both half-plane and blob modes
        s = A.Augmenter(cfg).apply_only(sample, "subset_mask", np.random.default_rng(seed))
        assert s.mask.sum() == round(0.5 * n) and not (s.mask & ~sample["mask"]).any()


def test_disabled_and_prob_zero_transforms_do_nothing(sample):
    cfg = AugmentConfig()
    for name in TRANSFORM_FIELDS:
        getattr(cfg, name).enabled = False
    aug = A.Augmenter(cfg)
    assert aug.names == []
    cfg2 = AugmentConfig()
    for name in TRANSFORM_FIELDS:
        getattr(cfg2, name).prob = 0.0
    clean = aug.state(sample).observation()
    for a in (aug, A.Augmenter(cfg2)):
        o = a(sample, np.random.default_rng(0)).observation()
        for k in clean:
            np.testing.assert_array_equal(o[k], clean[k])




@pytest.mark.parametrize("corr", [1.0, 4.0, 12.0])
def test_smooth_field_unit_std_and_gaussian_correlation(corr):
    f = A.smooth_field((96, 96), corr, np.random.default_rng(0))
    assert f.shape == (96, 96) and f.dtype == np.float32
    assert f.std() == pytest.approx(1.0, rel=1e-3) and abs(f.mean()) < 1e-4
    d = int(corr)
    r = np.mean([np.corrcoef(g[:, :-d].ravel(), g[:, d:].ravel())[0, 1]
                 for g in (A.smooth_field((96, 96), corr, np.random.default_rng(s)) for s in range(6))])
    assert r == pytest.approx(np.exp(-d * d / (4 * corr * corr)), abs=0.1)   # Gaussian filter of sigma corr


def test_dataset_noise_is_a_function_of_epoch_and_index(samples, est_cfg):
    ds = EstimatorDataset(samples, est_cfg, seed=0)
    a, b = ds[3], ds[3]
    np.testing.assert_array_equal(a["depth"], b["depth"])
    ds.set_epoch(1)
    c = ds[3]
    assert not np.array_equal(a["depth"], c["depth"]) or not np.array_equal(a["flow"], c["flow"])
    val = EstimatorDataset(samples, est_cfg, seed=0, stream="val", fixed_epoch=0)
    v0 = val[2]
    val.set_epoch(5)
    np.testing.assert_array_equal(v0["flow"], val[2]["flow"])
    assert a["imap"].shape == (4, 32, 32) and a["K"].dtype == np.float64


def test_transforms_run_in_a_fresh_random_order(sample):
    aug = _aug()
    calls: list[str] = []
    for t in aug.transforms:
        t.cfg.prob = 1.0
        orig = t.__call__
        t.__class__ = type(t.__class__.__name__, (t.__class__,),
                           {"__call__": lambda self, s, rng, _o=orig: (calls.append(self.name), _o(s, rng))[1]})
    orders = []
    for seed in range(3):
        calls.clear()
        aug(sample, np.random.default_rng(seed))
        orders.append(tuple(calls))
    assert all(sorted(o) == sorted(aug.names) for o in orders) and len(set(orders)) == 3


@pytest.mark.parametrize("persistent", [0.0, 1.0])
def test_persistent_depth_artefacts_keep_dz(sample, persistent):
    cfg = AugmentConfig()
    c = cfg.depth_mask_iter
    c.iters, c.area, c.p_zero, c.p_persistent = [1, 1], [0.2, 0.2], 0.0, persistent
    cfg.max_abs_dz = 0.0
    aug = A.Augmenter(cfg)
    o = aug.apply_only(sample, "depth_mask_iter", np.random.default_rng(1)).observation()
    clean = aug.state(sample).observation()
    moved = o["valid"] & (np.abs(o["depth"] - clean["depth"]) > 1e-4)
    assert moved.sum() > 10
    dz_err = np.abs(o["flow"][2] - clean["flow"][2])[moved]
    assert (dz_err.max() < 1e-5) if persistent else (dz_err.min() > 0.02)


def test_observation_drops_tracks_with_large_dz_like_the_labeler(sample):
    cfg = AugmentConfig()
    cfg.max_abs_dz = 0.1
    s = A.Augmenter(cfg).state(sample)
    s.depth1[5:9, :] += 0.2
    o = s.observation()
    m = sample["mask"]
    assert not o["valid"][5:9].any() and o["valid"][m].sum() == (m.sum() - m[5:9].sum())
    assert np.abs(o["flow"][2]).max() <= 0.1


def test_boundary_bias_shrinks_outline_tracks_towards_zero_and_leaves_the_interior():
    from motionfield.estimator.augment import AugState, FlowBoundaryBias
    from motionfield.estimator.config import FlowBoundaryBiasConfig

    mask = np.zeros((40, 40), bool)
    mask[5:35, 5:35] = True
    flow = np.stack([np.full((40, 40), 3.0, np.float32), np.full((40, 40), -2.0, np.float32)])
    s = AugState(mask=mask, depth0=np.where(mask, 0.5, 0).astype(np.float32),
                 depth1=np.where(mask, 0.5, 0).astype(np.float32), flow=flow.copy(), valid=mask.copy(),
                 visible=mask.copy(), px_scale=1.0)
    FlowBoundaryBias(FlowBoundaryBiasConfig(prob=1.0, shrink=[0.5, 0.5], width_px=[2.0, 2.0]))(
        s, np.random.default_rng(0))
    ratio = s.flow / flow
    assert np.allclose(ratio[0], ratio[1])                      # direction kept, magnitude shrunk
    assert 0.5 <= ratio[0, 5, 20] < 0.75                        # outline row: strongly pulled to 0
    assert ratio[0, 20, 20] == pytest.approx(1.0, abs=1e-3)     # centre (15 px in): untouched
    assert (ratio[0][~mask] == 1.0).all()


def _ramp_state(slope_m_per_px=0.001):
    from motionfield.estimator.augment import AugState

    mask = np.zeros((30, 30), bool)
    mask[5:25, 5:25] = True
    ramp = (0.5 + slope_m_per_px * np.arange(30, dtype=np.float32))[None, :].repeat(30, 0)
    d = np.where(mask, ramp, 0).astype(np.float32)
    return AugState(mask=mask, depth0=d.copy(), depth1=d.copy(), flow=np.zeros((2, 30, 30), np.float32),
                    valid=mask.copy(), visible=mask.copy(), px_scale=1.0)


def test_track_end_depth_carries_the_depth_gradient_along_the_tracking_error():
    s = _ramp_state(0.001)
    s.depth1[10, 10] += 0.004                                  # sensor noise already in frame 1 stays
    s.flow[0] += 0.5                                           # every track reported half a pixel to the right
    s.flow[0, 12, 24] += 3.0                                   # this one's end leaves the object
    s.follow_track_ends([0.02, 0.02], np.random.default_rng(0))
    o = s.observation()
    interior = np.zeros_like(s.mask)
    interior[5:25, 5:24] = True
    interior[10, 10] = interior[12, 24] = False
    np.testing.assert_allclose(o["flow"][2][interior], 0.0005, atol=1e-6)   # slope x error
    assert o["flow"][2, 10, 10] == pytest.approx(0.0045, abs=1e-6)
    assert o["flow"][2, 12, 24] == pytest.approx(0.02, abs=1e-6)              # background 2 cm behind


def test_track_end_depth_off_leaves_dz_exact_and_spares_outlier_tracks(sample):
    cfg = AugmentConfig()
    cfg.flow_xy_white.log_scale = [1.0, 1.0]
    exact = (sample["depth1"] - sample["depth0"])
    cfg.track_end_depth.enabled = False
    o = A.Augmenter(cfg).apply_only(sample, "flow_xy_white", np.random.default_rng(0)).observation()
    np.testing.assert_allclose(o["flow"][2][o["valid"]], exact[o["valid"]], atol=1e-6)
    cfg.track_end_depth.enabled = True
    o = A.Augmenter(cfg).apply_only(sample, "flow_xy_white", np.random.default_rng(0)).observation()
    assert np.abs(o["flow"][2][o["valid"]] - exact[o["valid"]]).max() > 1e-4
    # track_outliers looks up its own tracks' depth once; the final lookup does not move them again
    s = A.Augmenter(cfg).state(sample)
    A.TRANSFORMS["track_outliers"](cfg.track_outliers)(s, np.random.default_rng(1))
    before = s.depth1.copy()
    s.follow_track_ends(cfg.track_end_depth.bg_shift_m, np.random.default_rng(2))
    assert s.end_depth_set.any()
    np.testing.assert_array_equal(s.depth1[s.end_depth_set], before[s.end_depth_set])


def test_track_end_depth_leaves_tracks_without_a_clean_frame1_depth():
    s = _ramp_state(0.001)
    s.clean_depth1[12, 12] = 0.0                 # no frame-1 depth at this track's end in the clean sample...
    s.depth1[12, 12] = 0.8                       # ...but a background value filled in (occluded_tracks)
    s.flow[0] += 0.5
    s.follow_track_ends([0.02, 0.02], np.random.default_rng(0))
    assert s.depth1[12, 12] == pytest.approx(0.8)


def test_clean_samples_keep_only_the_clean_transforms(sample):
    import dataclasses

    from motionfield.config import ConfigError

    clean = _aug().state(sample).observation()
    none = A.Augmenter(dataclasses.replace(AugmentConfig(), clean_prob=1.0, clean_keep=[]))
    for seed in range(3):                                   # every sample clean, nothing kept: the exact input
        o = none(sample, np.random.default_rng(seed)).observation()
        for k in clean:
            np.testing.assert_array_equal(o[k], clean[k])
    q = A.Augmenter(dataclasses.replace(AugmentConfig(), clean_prob=1.0, clean_keep=["quantize"]))
    o = q(sample, np.random.default_rng(0)).observation()
    d = o["depth"][o["depth"] > 0]
    np.testing.assert_allclose(d * 1000.0, np.round(d * 1000.0), atol=1e-3)   # 1 mm steps, nothing else
    np.testing.assert_array_equal(o["flow"][:2], clean["flow"][:2])
    # off: the noise stream is the one before clean samples existed (no extra draw: the transform order is the
    # first thing drawn)
    off = dataclasses.replace(AugmentConfig(), clean_prob=0.0)
    calls = []

    class Recorder:
        def __init__(self, rng):
            self.rng = rng

        def __getattr__(self, name):
            calls.append(name)
            return getattr(self.rng, name)

    A.Augmenter(off)(sample, Recorder(np.random.default_rng(7)))
    assert calls[0] == "permutation", calls[:3]
    a = A.Augmenter(off)(sample, np.random.default_rng(7)).observation()
    b = A.Augmenter(dataclasses.replace(off, clean_keep=["depth_white"]))(
        sample, np.random.default_rng(7)).observation()
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])
    with pytest.raises(ConfigError, match="clean_keep"):
        AugmentConfig(clean_keep=["no_such_transform"])
    with pytest.raises(ConfigError, match="clean_prob"):
        AugmentConfig(clean_prob=1.5)


def test_track_patch_keeps_the_tracks_of_one_region(sample):
    cfg = AugmentConfig()
    cfg.track_patch.keep_frac = [0.2, 0.2]
    from scipy import ndimage

    base = A.Augmenter(cfg).state(sample)
    n = int((base.valid & base.mask).sum())

    def largest_part(valid):  # share of the kept tracks in the largest 8-connected region
        lab, _ = ndimage.label(valid, structure=np.ones((3, 3)))
        return np.bincount(lab.ravel())[1:].max() / valid.sum()

    rnd = np.zeros(base.valid.size, bool)
    rnd[np.random.default_rng(0).choice(np.flatnonzero(base.valid & base.mask), round(0.2 * n), replace=False)] = True
    assert largest_part(rnd.reshape(base.valid.shape)) < 0.5  # a random 20% is scattered
    for p_half_plane in (0.0, 1.0):  # blob, half-plane
        cfg.track_patch.p_half_plane = p_half_plane
        for seed in range(10):
            s = A.Augmenter(cfg).apply_only(sample, "track_patch", np.random.default_rng(seed))
            assert s.valid.sum() == round(0.2 * n) and not (s.valid & ~base.valid).any()
            assert largest_part(s.valid) > 0.7, (p_half_plane, seed)  # one patch
