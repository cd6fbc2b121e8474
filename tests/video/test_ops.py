"""Crops and resizes of whole videos keep the geometry: K follows, depth is never blended."""
from __future__ import annotations

import numpy as np
import pytest

from motionfield.geometry import project, unproject
from motionfield.video import Video, center_crop_box, crop_resize_video, select_frames
from tests.video.test_io import make_video


def test_crop_resize_keeps_projection_consistent():
    v = make_video(num_frames=3, h=48, w=64)
    box, out_hw = (10, 4, 42, 36), (64, 64)  # 32x32 crop upsampled x2
    c = crop_resize_video(v, box, out_hw)
    assert c.rgb.shape == (3, 64, 64, 3) and c.depth.shape == (3, 64, 64) and c.depth.dtype == np.float32
    # a 3D point seen at pixel (u, v) of the input projects where the crop mapping puts that pixel
    P = unproject(np.array([[20.0, 17.0]]), np.array([0.5]), v.K)
    uv_new = project(P, c.K)[0]
    np.testing.assert_allclose(uv_new, [(20 - 10 + 0.5) * 2 - 0.5, (17 - 4 + 0.5) * 2 - 0.5], atol=1e-9)
    # nearest-neighbour depth: every output value is an input value (no blending across edges / holes)
    assert np.isin(c.depth[0], v.depth[0]).all()
    assert c.masks["object"].dtype == bool and c.masks["object"].shape == (3, 64, 64)
    np.testing.assert_array_equal(c.depth_clean[1][::2, ::2], v.depth_clean[1][4:36, 10:42])
    np.testing.assert_allclose(c.boxes, [[(3 - 10) * 2, (4.5 - 4) * 2, (20 - 10) * 2, (30 - 4) * 2]])
    np.testing.assert_array_equal(c.poses["object"], v.poses["object"])
    assert c.meta["crops"] == [{"box": [10.0, 4.0, 42.0, 36.0], "out_hw": [64, 64]}]


def test_crop_past_the_border_is_zero_padded():
    v = make_video(num_frames=2, h=48, w=64)
    c = crop_resize_video(v, (-8, -8, 24, 24), (32, 32))
    assert (c.depth[:, :8, :] == 0).all() and (c.rgb[:, :, :8] == 0).all()
    assert not c.masks["object"][:, :8].any()


def test_center_crop_box_16_9_to_4_3():
    assert center_crop_box((720, 1280), 4 / 3) == (160, 0, 1120, 720)
    assert center_crop_box((480, 640), 4 / 3) == (0, 0, 640, 480)
    assert center_crop_box((600, 400), 4 / 3) == (0, 150, 400, 450)
    v = make_video(num_frames=2, h=36, w=64)
    c = crop_resize_video(v, center_crop_box(v.hw, 4 / 3), (24, 32))
    assert c.hw == (24, 32)
    np.testing.assert_allclose(c.K[0, 0] / c.K[1, 1], v.K[0, 0] / v.K[1, 1])


def test_select_frames():
    v = make_video(num_frames=5)
    s = select_frames(v, [3, 1])
    np.testing.assert_array_equal(s.rgb, v.rgb[[3, 1]])
    np.testing.assert_array_equal(s.poses["object"], v.poses["object"][[3, 1]])
    assert isinstance(s, Video) and s.num_frames == 2
    with pytest.raises(IndexError, match="out of range"):
        select_frames(v, [5])


def test_map_points_matches_the_crop_mapping():
    from motionfield.geometry import crop_resize_K
    from motionfield.video import map_points

    K = make_video().K
    box, out_hw = (10, 4, 42, 36), (48, 64)
    Kc = crop_resize_K(K, box, out_hw)
    p = np.array([[20.0, 17.0], [10.0, 4.0], [41.5, 35.25]])
    expect = np.stack([(p[:, 0] - 10 + 0.5) * 64 / 32 - 0.5, (p[:, 1] - 4 + 0.5) * 48 / 32 - 0.5], 1)
    np.testing.assert_allclose(map_points(p, K, Kc), expect, atol=1e-9)
    np.testing.assert_allclose(map_points(map_points(p, K, Kc), Kc, K), p, atol=1e-9)
