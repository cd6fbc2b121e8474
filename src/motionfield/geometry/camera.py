"""Pinhole camera geometry (OpenCV convention), intrinsics under crop / resize, and the intrinsics map.

Camera frame: x right, y down, z forward, metres. Pixel (u, v) = (column, row) with pixel centres at integer
coordinates, so an image of width W spans u in [-0.5, W - 0.5] at its pixel edges.
``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` float64, fx / fy in pixels (zero skew).
Boxes are ``(x0, y0, x1, y1)`` in pixel-EDGE coordinates: the box covers pixel centres x0 .. x1-1, y0 .. y1-1
(like a slice ``image[y0:y1, x0:x1]``).
"""
from __future__ import annotations

import math
from typing import Callable

import cv2
import numpy as np

from motionfield.geometry.errors import GeometryError, check_matrix


def make_K(fx: float, fy: float, cx: float, cy: float) -> np.ndarray:
    """Intrinsics matrix (3, 3) float64 from focal lengths fx, fy (pixels) and principal point (cx, cy) (pixels)."""
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=np.float64)
    check_K(K)
    return K


def K_from_fov(fov_y_deg: float, width: int, height: int) -> np.ndarray:
    """Intrinsics (3, 3) of a camera with vertical field of view `fov_y_deg` (degrees) and square pixels.

    fy = fx = (height / 2) / tan(fov_y / 2); principal point at the image centre ((W-1)/2, (H-1)/2).
    """
    if not 0.0 < fov_y_deg < 180.0:
        raise GeometryError(f"K_from_fov: fov_y_deg={fov_y_deg} must be in (0, 180)")
    if width <= 0 or height <= 0:
        raise GeometryError(f"K_from_fov: image size {width}x{height} must be positive")
    f = 0.5 * height / math.tan(math.radians(fov_y_deg) / 2.0)
    return make_K(f, f, (width - 1) / 2.0, (height - 1) / 2.0)


def check_K(K) -> np.ndarray:
    """`K` as a float64 (..., 3, 3) intrinsics array; raises GeometryError if non-finite or fx, fy <= 0."""
    K = check_matrix("K", K, 3, 3)
    if not np.isfinite(K).all():
        raise GeometryError(f"K: contains NaN or inf: {K.tolist()}")
    if np.any(K[..., 0, 0] <= 0) or np.any(K[..., 1, 1] <= 0):
        raise GeometryError(f"K: focal lengths must be positive, got fx={K[..., 0, 0]}, fy={K[..., 1, 1]}")
    return K


def _single_K(K) -> tuple[float, float, float, float]:
    K = check_K(K)
    if K.shape != (3, 3):
        raise GeometryError(f"K: expected one (3, 3) matrix, got {K.shape}")
    return K[0, 0], K[1, 1], K[0, 2], K[1, 2]


def project(points, K) -> np.ndarray:
    """Pixel coordinates of camera-frame points: (..., 3) metres -> uv (..., 2) pixels.

    u = fx x / z + cx, v = fy y / z + cy. Points need z > 0 (in front of the camera); at z = 0 the result is
    inf / nan, behind the camera it is the mirrored pixel. Mask such points first.
    """
    P = np.asarray(points, dtype=np.float64)
    if P.ndim < 1 or P.shape[-1] != 3:
        raise GeometryError(f"project: points must have shape (..., 3), got {P.shape}")
    fx, fy, cx, cy = _single_K(K)
    z = P[..., 2]
    return np.stack([fx * P[..., 0] / z + cx, fy * P[..., 1] / z + cy], axis=-1)


def unproject(uv, z, K) -> np.ndarray:
    """Camera-frame points of pixels uv (..., 2) at depths z (...) metres (broadcasting) -> (..., 3) metres.

    x = (u - cx) / fx * z, y = (v - cy) / fy * z. A depth of 0 gives the point (0, 0, 0).
    """
    uv = np.asarray(uv, dtype=np.float64)
    if uv.ndim < 1 or uv.shape[-1] != 2:
        raise GeometryError(f"unproject: uv must have shape (..., 2), got {uv.shape}")
    z = np.asarray(z, dtype=np.float64)
    fx, fy, cx, cy = _single_K(K)
    z, u, v = np.broadcast_arrays(z, uv[..., 0], uv[..., 1])
    return np.stack([(u - cx) / fx * z, (v - cy) / fy * z, z], axis=-1)


def pixel_grid(height: int, width: int) -> np.ndarray:
    """Pixel-centre coordinates (H, W, 2) float64 with [..., 0] = u (column) and [..., 1] = v (row)."""
    v, u = np.meshgrid(np.arange(height, dtype=np.float64), np.arange(width, dtype=np.float64), indexing="ij")
    return np.stack([u, v], axis=-1)


def depth_to_points(depth, K) -> np.ndarray:
    """Back-project a depth image (H, W) metres (0 = no measurement) to camera-frame points (H, W, 3) float64.

    Pixels without a measurement map to (0, 0, 0); select them with ``depth > 0``.
    """
    depth = np.asarray(depth)
    if depth.ndim != 2:
        raise GeometryError(f"depth_to_points: depth must have shape (H, W), got {depth.shape}")
    return unproject(pixel_grid(*depth.shape), depth.astype(np.float64), K)


# ---------------------------------------------------------------------------------------------- crop / resize


def crop_K(K, x0: float, y0: float) -> np.ndarray:
    """Intrinsics (..., 3, 3) after cropping the image so that pixel (x0, y0) becomes pixel (0, 0)."""
    K = check_K(K).copy()
    K[..., 0, 2] -= x0
    K[..., 1, 2] -= y0
    return K


def resize_K(K, in_hw: tuple[int, int], out_hw: tuple[int, int]) -> np.ndarray:
    """Intrinsics (..., 3, 3) after resizing an image from in_hw = (H, W) to out_hw = (H', W').

    Pixel-centre convention of cv2.resize: u' = (u + 0.5) * s_x - 0.5 with s_x = W' / W (same for v).
    """
    (h, w), (h2, w2) = in_hw, out_hw
    if min(h, w, h2, w2) <= 0:
        raise GeometryError(f"resize_K: sizes must be positive, got in_hw={in_hw}, out_hw={out_hw}")
    sx, sy = w2 / w, h2 / h
    K = check_K(K).copy()
    K[..., 0, 0] *= sx
    K[..., 1, 1] *= sy
    K[..., 0, 2] = (K[..., 0, 2] + 0.5) * sx - 0.5
    K[..., 1, 2] = (K[..., 1, 2] + 0.5) * sy - 0.5
    return K


def _box(box) -> tuple[float, float, float, float]:
    if len(box) != 4:
        raise GeometryError(f"box must be (x0, y0, x1, y1), got {box}")
    x0, y0, x1, y1 = (float(b) for b in box)
    if not all(math.isfinite(b) for b in (x0, y0, x1, y1)) or x1 <= x0 or y1 <= y0:
        raise GeometryError(f"box (x0, y0, x1, y1) = {tuple(box)} must be finite with x1 > x0 and y1 > y0")
    return x0, y0, x1, y1


def crop_resize_K(K, box, out_hw: tuple[int, int]) -> np.ndarray:
    """Intrinsics (..., 3, 3) of the crop `box` = (x0, y0, x1, y1) (pixel edges) resized to out_hw = (H', W').

    Matches ``crop_resize(image, box, out_hw)``: a pixel (u, v) of the input lands at
    ((u - x0 + 0.5) * W' / (x1 - x0) - 0.5, (v - y0 + 0.5) * H' / (y1 - y0) - 0.5).
    """
    x0, y0, x1, y1 = _box(box)
    return resize_K(crop_K(K, x0, y0), (y1 - y0, x1 - x0), out_hw)


_CV2_INTERP = {"linear": cv2.INTER_LINEAR, "nearest": cv2.INTER_NEAREST_EXACT}
# dtypes cv2.resize handles without changing them, per interpolation.
_CV2_DTYPES = {
    "linear": {np.dtype(t) for t in (np.uint8, np.uint16, np.int16, np.float32, np.float64)},
    "nearest": {np.dtype(t) for t in (bool, np.uint8, np.int8, np.uint16, np.int16, np.int32, np.float16,
                                      np.float32, np.float64)},
}


def crop_resize(image, box, out_hw: tuple[int, int], interp: str = "linear") -> np.ndarray:
    """Crop `box` = (x0, y0, x1, y1) (integer pixel edges) out of `image` and resize it to out_hw = (H', W').

    image: (H, W) or (H, W, C) of any cv2-supported dtype; parts of the box outside the image are zero.
    interp: "linear" (cv2.INTER_LINEAR; images) or "nearest" (cv2.INTER_NEAREST_EXACT; masks, depth, labels).
    Both use the pixel-centre convention of ``crop_resize_K``, so K updated by it stays exact for the output.
    Returns (H', W') or (H', W', C), same dtype. Linear downsampling does not low-pass filter.
    """
    if interp not in _CV2_INTERP:
        raise GeometryError(f"crop_resize: interp={interp!r} must be one of {sorted(_CV2_INTERP)}")
    image = np.asarray(image)
    if image.ndim not in (2, 3):
        raise GeometryError(f"crop_resize: image must be (H, W) or (H, W, C), got {image.shape}")
    if image.dtype not in _CV2_DTYPES[interp]:
        raise GeometryError(
            f"crop_resize: dtype {image.dtype} unsupported with interp={interp!r} "
            f"(supported: {sorted(str(d) for d in _CV2_DTYPES[interp])})"
        )
    x0, y0, x1, y1 = _box(box)
    if not all(float(b).is_integer() for b in (x0, y0, x1, y1)):
        raise GeometryError(f"crop_resize: box {tuple(box)} must have integer coordinates")
    x0, y0, x1, y1 = int(x0), int(y0), int(x1), int(y1)
    h2, w2 = (int(s) for s in out_hw)
    if h2 <= 0 or w2 <= 0:
        raise GeometryError(f"crop_resize: out_hw={out_hw} must be positive")
    H, W = image.shape[:2]
    crop = np.zeros((y1 - y0, x1 - x0) + image.shape[2:], dtype=image.dtype)
    sx0, sy0, sx1, sy1 = max(x0, 0), max(y0, 0), min(x1, W), min(y1, H)
    if sx1 > sx0 and sy1 > sy0:
        crop[sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0] = image[sy0:sy1, sx0:sx1]
    out = cv2.resize(crop, (w2, h2), interpolation=_CV2_INTERP[interp])
    return out.reshape((h2, w2) + image.shape[2:])


def sample_on_mask(field: np.ndarray, mask: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Sample a ``C,H,W`` field (defined on the ``H,W`` bool ``mask``) at ``N,2`` pixel coordinates (u, v) -> ``N,C``.

    Bilinear over the four neighbours that lie on the mask (weights renormalised); where none does, the value
    of the nearest mask pixel. Coordinates are clamped to the image.
    """
    from scipy import ndimage

    C, H, W = field.shape
    uv = np.asarray(uv, np.float64).reshape(-1, 2)
    u = np.clip(uv[:, 0], 0.0, W - 1.0)
    v = np.clip(uv[:, 1], 0.0, H - 1.0)
    u0 = np.clip(np.floor(u).astype(np.int64), 0, max(W - 2, 0))
    v0 = np.clip(np.floor(v).astype(np.int64), 0, max(H - 2, 0))
    fu, fv = u - u0, v - v0
    acc = np.zeros((uv.shape[0], C))
    wsum = np.zeros(uv.shape[0])
    m = mask.astype(np.float64)
    for du, dv, w in ((0, 0, (1 - fu) * (1 - fv)), (1, 0, fu * (1 - fv)), (0, 1, (1 - fu) * fv), (1, 1, fu * fv)):
        uu, vv = np.minimum(u0 + du, W - 1), np.minimum(v0 + dv, H - 1)
        ww = w * m[vv, uu]
        acc += ww[:, None] * field[:, vv, uu].T
        wsum += ww
    out = acc / np.maximum(wsum, 1e-12)[:, None]
    lost = wsum <= 1e-9
    if lost.any() and mask.any():
        _, (iv, iu) = ndimage.distance_transform_edt(~mask, return_indices=True)
        nu, nv = np.rint(u[lost]).astype(np.int64), np.rint(v[lost]).astype(np.int64)
        out[lost] = field[:, iv[nv, nu], iu[nv, nu]].T
    return out


def square_box_around_mask(mask, margin: float = 0.15, min_size: int = 16) -> tuple[int, int, int, int]:
    """Integer square box (x0, y0, x1, y1) (pixel edges) centred on the bounding box of a boolean mask (H, W).

    Side = max(min_size, ceil(max(bbox_w, bbox_h) * (1 + 2 * margin))) pixels, i.e. `margin` times the bbox
    side on each side. The box may extend past the image; ``crop_resize`` zero-pads there.
    """
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise GeometryError(f"square_box_around_mask: mask must be (H, W), got {mask.shape}")
    if margin < 0 or min_size < 1:
        raise GeometryError(f"square_box_around_mask: margin={margin} must be >= 0 and min_size={min_size} >= 1")
    rows = np.flatnonzero(mask.any(axis=1))
    cols = np.flatnonzero(mask.any(axis=0))
    if rows.size == 0:
        raise GeometryError("square_box_around_mask: mask is empty")
    bx0, bx1, by0, by1 = cols[0], cols[-1] + 1, rows[0], rows[-1] + 1
    side = max(int(min_size), int(math.ceil(max(bx1 - bx0, by1 - by0) * (1.0 + 2.0 * margin) - 1e-9)))
    x0 = int(math.floor((bx0 + bx1 - side) / 2.0 + 0.5))
    y0 = int(math.floor((by0 + by1 - side) / 2.0 + 0.5))
    return x0, y0, x0 + side, y0 + side


# ---------------------------------------------------------------------------------------------- intrinsics map


def _coords_channels(K, H, W, f_ref, scale) -> list[np.ndarray]:
    fx, fy, cx, cy = _single_K(K)
    v = (np.arange(H, dtype=np.float64) - cy) / fy
    u = (np.arange(W, dtype=np.float64) - cx) / fx
    return [np.broadcast_to(v[:, None], (H, W)), np.broadcast_to(u[None, :], (H, W))]


def _inv_focal_channels(K, H, W, f_ref, scale) -> list[np.ndarray]:
    fx, fy, _, _ = _single_K(K)
    return [np.full((H, W), scale * (f_ref / fy - 1.0)), np.full((H, W), scale * (f_ref / fx - 1.0))]


def _full_channels(K, H, W, f_ref, scale) -> list[np.ndarray]:
    return _coords_channels(K, H, W, f_ref, scale) + _inv_focal_channels(K, H, W, f_ref, scale)


def _no_channels(K, H, W, f_ref, scale) -> list[np.ndarray]:
    _single_K(K)
    return []


_INTRINSICS_MAP_VARIANTS: dict[str, Callable[..., list[np.ndarray]]] = {
    "full": _full_channels,
    "coords": _coords_channels,
    "inv_focal": _inv_focal_channels,
    "none": _no_channels,
}
INTRINSICS_MAP_CHANNELS: dict[str, int] = {"full": 4, "coords": 2, "inv_focal": 2, "none": 0}


def intrinsics_map(K, H: int, W: int, variant: str = "full", f_ref: float = 500.0,
                   scale: float = 1.0) -> np.ndarray:
    """Dense intrinsics map (paper Eq. 1) for an image (H, W) with intrinsics K -> (C, H, W) float32.

    Channels of "full": ((v - cy) / fy, (u - cx) / fx, s (f_ref / fy - 1), s (f_ref / fx - 1)), the inverse
    focal lengths normalised to O(1) around a reference focal length `f_ref` (pixels) with scale s = `scale`.
    "coords" keeps the first two channels, "inv_focal" the last two, "none" none (C = 0);
    ``INTRINSICS_MAP_CHANNELS[variant]`` is C. For crops / resizes, pass the K from ``crop_resize_K``.
    """
    if variant not in _INTRINSICS_MAP_VARIANTS:
        raise GeometryError(f"intrinsics_map: variant={variant!r} must be one of {sorted(_INTRINSICS_MAP_VARIANTS)}")
    if H <= 0 or W <= 0:
        raise GeometryError(f"intrinsics_map: size {H}x{W} must be positive")
    if not f_ref > 0:
        raise GeometryError(f"intrinsics_map: f_ref={f_ref} must be > 0")
    channels = _INTRINSICS_MAP_VARIANTS[variant](K, H, W, f_ref, scale)
    if not channels:
        return np.zeros((0, H, W), dtype=np.float32)
    return np.stack(channels).astype(np.float32)


DEPTH_LOOKUPS = ("nearest", "bilinear")  # how a depth image is read at a sub-pixel point


def edge_aware_bilinear(points: np.ndarray, depth: np.ndarray, z_nearest: np.ndarray, edge_tol_m: float
                        ) -> np.ndarray:
    """Depth at sub-pixel ``points`` (``N,2``, u, v): bilinear over the four neighbours that have a depth within
    ``edge_tol_m`` of ``z_nearest`` (the nearest pixel's, ``N``), weights renormalised; ``z_nearest`` where it is
    0 (a hole stays a hole) or no neighbour qualifies. The nearest pixel always qualifies when it is one of the
    four, so a depth edge or a hole next to the point never mixes in."""
    h, w = depth.shape
    p = np.asarray(points, np.float64).reshape(-1, 2)
    p = np.where(np.isfinite(p), p, 0.0)
    u = np.clip(p[:, 0], 0.0, w - 1.0)
    v = np.clip(p[:, 1], 0.0, h - 1.0)
    u0 = np.clip(np.floor(u).astype(np.int64), 0, max(w - 2, 0))
    v0 = np.clip(np.floor(v).astype(np.int64), 0, max(h - 2, 0))
    fu, fv = u - u0, v - v0
    zn = np.asarray(z_nearest, np.float64)
    acc = np.zeros(len(p))
    wsum = np.zeros(len(p))
    d = np.asarray(depth, np.float64)
    for du, dv, wt in ((0, 0, (1 - fu) * (1 - fv)), (1, 0, fu * (1 - fv)), (0, 1, (1 - fu) * fv), (1, 1, fu * fv)):
        z = d[np.minimum(v0 + dv, h - 1), np.minimum(u0 + du, w - 1)]
        ok = (z > 0) & (np.abs(z - zn) <= edge_tol_m)
        acc += wt * ok * z
        wsum += wt * ok
    use = (zn > 0) & (wsum > 1e-9)
    return np.where(use, acc / np.maximum(wsum, 1e-12), zn).astype(np.float32)
