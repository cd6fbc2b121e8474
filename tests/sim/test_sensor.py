"""The stereo depth sensor model: shadows on the right side of the geometry, z^2 noise, flying pixels, motion
dropouts; off = clean depth."""
import copy

import numpy as np
import pytest

from motionfield.geometry import K_from_fov
from motionfield.sim.config import SensorConfig
from motionfield.sim.paths import pose
from motionfield.sim.sensor import DepthSensor, depth_edges, smooth_normal, stereo_shadow

from tests.sim.helpers import PARKED, world_with_box

K = K_from_fov(42.5, 160, 120)


def quiet(**kw) -> SensorConfig:
    """Only the named effects on."""
    base = dict(stereo_shadows=False, disparity_noise_px=0.0, disparity_corr_noise_px=0.0, flying_prob=0.0,
                edge_dropout_prob=0.0, dropout_base=0.0, dropout_motion=0.0, depth_unit_m=0.0)
    base.update(kw)
    return SensorConfig(**base)


def test_disabled_sensor_returns_clean_depth():
    d = np.full((120, 160), 0.5, np.float32)
    out = DepthSensor(SensorConfig(enabled=False), K, d.shape)(d, np.random.default_rng(0))
    np.testing.assert_array_equal(out, d)


def test_noise_std_grows_with_distance_squared():
    cfg = quiet(disparity_noise_px=0.05, disparity_corr_noise_px=0.08)
    sensor = DepthSensor(cfg, K, (120, 160))
    stds = []
    for z in (0.4, 0.8):
        d = np.full((120, 160), z, np.float32)
        err = np.concatenate([(sensor(d, np.random.default_rng(s)) - d).ravel() for s in range(4)])
        stds.append(err.std())
        assert err.std() == pytest.approx(float(sensor.depth_std(z)), rel=0.3)
    assert stds[1] / stds[0] == pytest.approx(4.0, rel=0.3)


def test_noise_is_of_the_order_of_a_real_d435():
    """A real D435 recording: at ~0.53 m, median |error| ~1 mm, p90 ~2 mm (default config, full sensor)."""
    d = np.full((120, 160), 0.53, np.float32)
    sensor = DepthSensor(SensorConfig(stereo_shadows=False), K, d.shape)
    out = sensor(d, np.random.default_rng(0))
    err = np.abs(out - d)[out > 0]
    assert 0.3e-3 <= np.median(err) <= 2e-3 and 1e-3 <= np.percentile(err, 90) <= 4e-3


def test_flying_pixels_lie_between_foreground_and_background():
    d = np.full((64, 64), 0.6, np.float32)
    d[:, :32] = 0.4
    cfg = quiet(flying_prob=1.0, native_width=64)          # render at the native resolution: every edge pixel
    out = DepthSensor(cfg, K_from_fov(42.5, 64, 64), d.shape)(d, np.random.default_rng(0))
    edge, _, _ = depth_edges(d, 0.01)
    assert edge[:, 31:33].all() and not edge[:, :30].any()
    between = (out > 0.4 + 1e-4) & (out < 0.6 - 1e-4)
    assert between[:, 31:33].mean() > 0.9 and not between[:, :30].any() and not between[:, 34:].any()


def test_dropouts_grow_with_motion_speed():
    sensor = DepthSensor(quiet(dropout_base=0.02, dropout_motion=0.5), K, (120, 160))
    d = np.full((120, 160), 0.5, np.float32)
    holes = []
    for speed in (0.0, 0.1, 0.5):
        vel = np.zeros((120, 160, 3))
        vel[..., 0] = speed
        holes.append(np.mean([(sensor(d, np.random.default_rng(s), velocity=vel) == 0).mean() for s in range(4)]))
    assert holes[0] < 0.05 and holes[0] < holes[1] < holes[2] and holes[2] > 0.15


def test_correlated_noise_is_standard_and_smooth():
    f = smooth_normal((120, 160), 10.0, np.random.default_rng(0))
    assert abs(f.mean()) < 1e-5 and f.std() == pytest.approx(1.0, rel=1e-4)
    assert np.corrcoef(f[:, :-1].ravel(), f[:, 1:].ravel())[0, 1] > 0.8


def test_stereo_shadow_of_a_synthetic_step():
    """A near strip in front of a far wall: the wall just left of the strip is hidden from the right imager."""
    d = np.full((10, 160), 1.0, np.float32)
    d[:, 80:100] = 0.5
    holes = stereo_shadow(d, _right_view(d, K, 0.05), K, 0.05)
    width = K[0, 0] * 0.05 * (1 / 0.5 - 1 / 1.0)                 # disparity difference in pixels
    left = holes[:, 80 - int(width) + 1:80]
    assert left.all() and not holes[:, 100:].any() and not holes[:, 82:98].any()


def _right_view(d: np.ndarray, K: np.ndarray, b: float) -> np.ndarray:
    """Depth seen by the right imager of a scene of fronto-parallel strips (z-buffer splat per column)."""
    out = np.full(d.shape, np.inf, np.float32)
    w = d.shape[1]
    for u in range(w):
        z = d[:, u]
        ur = np.round(u - K[0, 0] * b / z).astype(int)
        for r in range(d.shape[0]):
            if 0 <= ur[r] < w:
                out[r, ur[r]] = min(out[r, ur[r]], z[r])
    # fill the columns the splat skipped (strip widths change by < 1 px)
    for r in range(d.shape[0]):
        row = out[r]
        for u in range(1, w):
            if not np.isfinite(row[u]):
                row[u] = row[u - 1]
    return np.where(np.isfinite(out), out, 0.0)


@pytest.fixture(scope="module")
def box_scene(_smoke_sim):
    cfg = copy.deepcopy(_smoke_sim)
    cfg.camera.width, cfg.camera.height = 320, 240
    cfg.sensor.strength = 0.0            # random effects off: only the geometric stereo shadows
    w = world_with_box(cfg, [0.05, 0.05, 0.08])
    yield w
    w.close()


def test_rendered_shadow_is_on_the_left_of_a_box(box_scene):
    """With the second imager to the right (+x), holes fall on the background left of the box's edge, never
    on its right."""
    w = box_scene
    w.reset(PARKED, seed=0, bodies={"box": pose(np.eye(3), [0.5, 0.0, 0.0])})
    obs = w.render()
    mask = obs.masks["box"]
    holes = (obs.depth == 0) & (obs.depth_clean > 0)
    left, right = [], []
    for r in np.flatnonzero(mask.any(axis=1)):
        cols = np.flatnonzero(mask[r])
        left.append(holes[r, cols[0] - 2:cols[0]].mean())
        right.append(holes[r, cols[-1] + 1:cols[-1] + 3].mean())
    assert np.mean(left) > 0.6 and np.mean(right) < 0.05
    assert holes[mask].mean() < 0.05         # the box's own (front) surface is seen by both imagers
