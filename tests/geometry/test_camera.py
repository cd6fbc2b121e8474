import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motionfield.geometry import (
    INTRINSICS_MAP_CHANNELS,
    GeometryError,
    K_from_fov,
    crop_K,
    crop_resize,
    crop_resize_K,
    depth_to_points,
    intrinsics_map,
    make_K,
    project,
    resize_K,
    square_box_around_mask,
    unproject,
)

seeds = st.integers(0, 2**32 - 1)


def _random_K(rng, H=48, W=64):
    return make_K(rng.uniform(30, 200), rng.uniform(30, 200), rng.uniform(0, W - 1), rng.uniform(0, H - 1))


def test_K_from_fov():
    K = K_from_fov(45.0, 640, 480)
    f = 240.0 / math.tan(math.radians(22.5))
    np.testing.assert_allclose(K, [[f, 0, 319.5], [0, f, 239.5], [0, 0, 1]])
    # The top edge of the image (v = -0.5) sees the ray at half the vertical field of view.
    top = unproject(np.array([319.5, -0.5]), 1.0, K)
    np.testing.assert_allclose(math.degrees(math.atan2(-top[1], top[2])), 22.5)
    for bad in (0.0, 180.0, -5.0):
        with pytest.raises(GeometryError, match="fov"):
            K_from_fov(bad, 64, 64)
    with pytest.raises(GeometryError):
        make_K(-1.0, 1.0, 0.0, 0.0)


@settings(max_examples=80, deadline=None)
@given(seeds)
def test_project_unproject_roundtrip(seed):
    rng = np.random.default_rng(seed)
    K = _random_K(rng)
    uv = rng.uniform(-10, 80, size=(5, 7, 2))
    z = rng.uniform(0.1, 3.0, size=(5, 7))
    X = unproject(uv, z, K)
    assert X.shape == (5, 7, 3)
    np.testing.assert_allclose(X[..., 2], z)
    np.testing.assert_allclose(project(X, K), uv, atol=1e-10)
    np.testing.assert_allclose(unproject(project(X, K), X[..., 2], K), X, atol=1e-12)


def test_depth_to_points():
    K = make_K(100.0, 110.0, 3.0, 2.0)
    depth = np.full((4, 6), 0.5, dtype=np.float32)
    depth[1, 2] = 0.0
    X = depth_to_points(depth, K)
    assert X.shape == (4, 6, 3) and X.dtype == np.float64
    np.testing.assert_array_equal(X[1, 2], 0.0)
    np.testing.assert_allclose(X[3, 5], unproject(np.array([5.0, 3.0]), 0.5, K))
    np.testing.assert_allclose(X[2, 3], [0.0, 0.0, 0.5])  # principal point
    with pytest.raises(GeometryError):
        depth_to_points(np.zeros((2, 3, 1)), K)


def test_resize_K_pixel_centre_convention():
    K = make_K(100.0, 100.0, 31.5, 23.5)  # centre of a 64x48 image
    K2 = resize_K(K, (48, 64), (24, 32))
    np.testing.assert_allclose(K2[:2, 2], [15.5, 11.5])  # still the image centre
    np.testing.assert_allclose([K2[0, 0], K2[1, 1]], [50.0, 50.0])
    np.testing.assert_allclose(resize_K(K2, (24, 32), (48, 64)), K)
    np.testing.assert_allclose(resize_K(K, (48, 64), (48, 64)), K)
    np.testing.assert_allclose(crop_K(K, 10, 5)[:2, 2], [21.5, 18.5])
    np.testing.assert_allclose(crop_resize_K(K, (0, 0, 64, 48), (48, 64)), K)


def _ramp_image(H, W):
    """(H, W, 2) float64 image whose pixel (v, u) holds its own coordinates (u, v)."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    return np.stack([u, v], axis=-1)


@settings(max_examples=60, deadline=None)
@given(seeds)
def test_crop_resize_K_agrees_with_crop_resize(seed):
    """A 3D point projects with the new K to where crop_resize puts the pixel that saw it."""
    rng = np.random.default_rng(seed)
    H, W = 48, 64
    K = _random_K(rng, H, W)
    side_w, side_h = int(rng.integers(16, 60)), int(rng.integers(16, 60))
    x0, y0 = int(rng.integers(-8, W // 2)), int(rng.integers(-8, H // 2))
    box = (x0, y0, x0 + side_w, y0 + side_h)
    out_hw = (int(rng.integers(8, 80)), int(rng.integers(8, 80)))
    K2 = crop_resize_K(K, box, out_hw)
    out = crop_resize(_ramp_image(H, W), box, out_hw, interp="linear")
    assert out.shape == out_hw + (2,)
    # Output pixel centres and the input coordinates they sample (pixel-centre convention).
    v2, u2 = np.mgrid[0:out_hw[0], 0:out_hw[1]].astype(np.float64)
    u_src = (u2 + 0.5) * side_w / out_hw[1] - 0.5 + x0
    v_src = (v2 + 0.5) * side_h / out_hw[0] - 0.5 + y0
    # Linear interpolation of the ramp is exact away from the image border and the crop border (replicated).
    ok = (u_src >= max(x0, 0)) & (u_src <= min(x0 + side_w, W) - 1) & (v_src >= max(y0, 0)) & \
        (v_src <= min(y0 + side_h, H) - 1)
    assert ok.sum() >= 4
    z = rng.uniform(0.2, 2.0, size=ok.sum())
    X = unproject(out[ok], z, K)  # the 3D points seen at the sampled input pixels
    # cv2 computes its interpolation weights in float32: agreement to ~1e-5 px.
    np.testing.assert_allclose(project(X, K2), np.stack([u2[ok], v2[ok]], axis=-1), atol=1e-4)
    # The intrinsics map of the crop carries the same ray directions as the original camera.
    imap = intrinsics_map(K2, *out_hw, variant="coords")
    np.testing.assert_allclose(imap[0][ok], (out[ok][:, 1] - K[1, 2]) / K[1, 1], atol=1e-5)
    np.testing.assert_allclose(imap[1][ok], (out[ok][:, 0] - K[0, 2]) / K[0, 0], atol=1e-5)


@settings(max_examples=40, deadline=None)
@given(seeds)
def test_crop_resize_nearest_picks_the_nearest_source_pixel(seed):
    rng = np.random.default_rng(seed)
    H, W = 40, 50
    labels = np.arange(H * W, dtype=np.int32).reshape(H, W)
    x0, y0 = int(rng.integers(0, 20)), int(rng.integers(0, 15))
    box = (x0, y0, x0 + int(rng.integers(4, 30)), y0 + int(rng.integers(4, 25)))
    out_hw = (int(rng.integers(3, 60)), int(rng.integers(3, 60)))
    out = crop_resize(labels, box, out_hw, interp="nearest")
    assert out.dtype == np.int32 and out.shape == out_hw
    K2 = crop_resize_K(make_K(1.0, 1.0, 0.0, 0.0), box, out_hw)  # K2 maps input pixels to output pixels
    v2, u2 = np.mgrid[0:out_hw[0], 0:out_hw[1]].astype(np.float64)
    u_src, v_src = (u2 - K2[0, 2]) / K2[0, 0], (v2 - K2[1, 2]) / K2[1, 1]
    assert np.all(np.abs(out % W - u_src) <= 0.5 + 1e-9)
    assert np.all(np.abs(out // W - v_src) <= 0.5 + 1e-9)


def test_crop_resize_padding_dtypes_and_channels():
    img = np.full((10, 10, 3), 7, dtype=np.uint8)
    out = crop_resize(img, (-5, -5, 5, 5), (10, 10), interp="nearest")  # same size: a pure shift
    assert out.dtype == np.uint8 and out.shape == (10, 10, 3)
    assert not out[:5].any() and not out[:, :5].any()
    assert (out[5:, 5:] == 7).all()
    out1 = crop_resize(np.ones((10, 10, 1), np.float32), (0, 0, 10, 10), (5, 5))
    assert out1.shape == (5, 5, 1) and out1.dtype == np.float32
    mask = np.zeros((10, 10), bool)
    mask[2:6, 3:7] = True
    m2 = crop_resize(mask, (0, 0, 10, 10), (20, 20), interp="nearest")
    assert m2.dtype == bool and m2.sum() == 4 * mask.sum()
    assert not crop_resize(mask, (20, 20, 30, 30), (4, 4), interp="nearest").any()  # fully outside
    many = crop_resize(np.ones((8, 8, 9), np.float32), (0, 0, 8, 8), (4, 4))
    assert many.shape == (4, 4, 9)
    with pytest.raises(GeometryError, match="interp"):
        crop_resize(img, (0, 0, 5, 5), (4, 4), interp="cubic")
    with pytest.raises(GeometryError, match="dtype"):
        crop_resize(mask, (0, 0, 5, 5), (4, 4), interp="linear")
    with pytest.raises(GeometryError, match="integer"):
        crop_resize(img, (0.5, 0, 5, 5), (4, 4))
    with pytest.raises(GeometryError, match="box"):
        crop_resize(img, (5, 0, 5, 5), (4, 4))


@settings(max_examples=60, deadline=None)
@given(seeds, st.floats(0.0, 0.5), st.integers(1, 40))
def test_square_box_around_mask(seed, margin, min_size):
    rng = np.random.default_rng(seed)
    mask = np.zeros((60, 80), bool)
    x0, y0 = int(rng.integers(0, 79)), int(rng.integers(0, 59))
    x1, y1 = int(rng.integers(x0 + 1, 81)), int(rng.integers(y0 + 1, 61))
    mask[y0:y1, x0:x1] = rng.random((y1 - y0, x1 - x0)) < 0.5
    mask[y0, x0] = mask[y1 - 1, x1 - 1] = True
    bx0, by0, bx1, by1 = square_box_around_mask(mask, margin=margin, min_size=min_size)
    assert all(isinstance(b, int) for b in (bx0, by0, bx1, by1))
    side = bx1 - bx0
    assert by1 - by0 == side
    assert side >= min_size and side >= math.ceil(max(x1 - x0, y1 - y0) * (1 + 2 * margin) - 1e-9)
    assert bx0 <= x0 and by0 <= y0 and bx1 >= x1 and by1 >= y1  # contains the mask
    assert abs((bx0 + bx1) - (x0 + x1)) <= 1 and abs((by0 + by1) - (y0 + y1)) <= 1  # centred to half a pixel
    with pytest.raises(GeometryError, match="empty"):
        square_box_around_mask(np.zeros((5, 5), bool))


@settings(max_examples=40, deadline=None)
@given(seeds, st.floats(0.1, 4.0))
def test_intrinsics_map_values(seed, scale):
    rng = np.random.default_rng(seed)
    H, W = 24, 32
    cx, cy = int(rng.integers(0, W)), int(rng.integers(0, H))
    fx, fy = rng.uniform(50, 900, size=2)
    K = make_K(fx, fy, cx, cy)
    full = intrinsics_map(K, H, W, "full", f_ref=400.0, scale=scale)
    assert full.shape == (4, H, W) and full.dtype == np.float32
    np.testing.assert_array_equal(full[:2, cy, cx], 0.0)  # coordinates vanish at the principal point
    np.testing.assert_allclose(full[2], scale * (400.0 / fy - 1.0), rtol=1e-6)
    np.testing.assert_allclose(full[3], scale * (400.0 / fx - 1.0), rtol=1e-6)
    np.testing.assert_allclose(full[0, :, 0], (np.arange(H) - cy) / fy, rtol=1e-6)  # rows: v
    np.testing.assert_allclose(full[1, 0, :], (np.arange(W) - cx) / fx, rtol=1e-6)  # columns: u
    np.testing.assert_array_equal(intrinsics_map(K, H, W, "coords", f_ref=400.0, scale=scale), full[:2])
    np.testing.assert_array_equal(intrinsics_map(K, H, W, "inv_focal", f_ref=400.0, scale=scale), full[2:])
    assert intrinsics_map(K, H, W, "none").shape == (0, H, W)
    for variant, c in INTRINSICS_MAP_CHANNELS.items():
        assert intrinsics_map(K, H, W, variant).shape[0] == c
    np.testing.assert_allclose(intrinsics_map(make_K(500.0, 500.0, 0, 0), 2, 2)[2:], 0.0)  # f = f_ref


def test_intrinsics_map_errors():
    K = make_K(100.0, 100.0, 5.0, 5.0)
    with pytest.raises(GeometryError, match="variant"):
        intrinsics_map(K, 8, 8, "bogus")
    with pytest.raises(GeometryError, match="size"):
        intrinsics_map(K, 0, 8)
    with pytest.raises(GeometryError, match="K"):
        intrinsics_map(np.full((3, 3), np.nan), 8, 8)


def test_sample_on_mask_non_square_bilinear_and_nearest_mask_fallback():
    from motionfield.geometry import sample_on_mask

    H, W = 4, 6
    field = np.arange(H * W, dtype=np.float64).reshape(1, H, W)      # value = 6 v + u: linear
    mask = np.ones((H, W), bool)
    np.testing.assert_allclose(sample_on_mask(field, mask, np.array([[4.5, 2.25]]))[:, 0], [6 * 2.25 + 4.5])
    lone = np.zeros((H, W), bool)
    lone[1, 5] = True                                                 # one mask pixel, far from the query
    np.testing.assert_allclose(sample_on_mask(field, lone, np.array([[0.0, 3.0]]))[:, 0], [11.0])
