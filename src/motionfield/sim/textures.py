"""Procedural textures (deterministic per rng): multi-scale colour noise with speckle, so that optical flow and
point trackers find features on every object and on the table at any rendering resolution."""
from __future__ import annotations

import cv2
import mujoco
import numpy as np


def periodic_noise(rng: np.random.Generator, shape: tuple[int, ...], wavelengths, channels: int) -> np.ndarray:
    """(*shape[:-2], H, W, channels) float32 standard-normal noise, periodic in H and W (a tiled texture shows
    no seams), with equal power at each of ``wavelengths`` (texels): white noise filtered in the Fourier
    domain by a sum of Gaussian low-passes (one FFT for every octave, channel and face)."""
    h, w = shape[-2:]
    fy, fx = np.fft.fftfreq(h), np.fft.fftfreq(w)
    r2 = fy[:, None] ** 2 + fx[None, :] ** 2
    gains = [np.exp(-0.5 * r2 * (np.pi * wl / 2.0) ** 2) * wl for wl in wavelengths]   # ~equal variance each
    gain = np.sqrt(np.sum(np.square(gains), axis=0))[..., None]
    spec = np.fft.fft2(rng.standard_normal((*shape, channels)), axes=(-3, -2)) * gain
    out = np.real(np.fft.ifft2(spec, axes=(-3, -2)))
    out -= out.mean(axis=(-3, -2), keepdims=True)
    return (out / np.maximum(out.std(axis=(-3, -2), keepdims=True), 1e-9)).astype(np.float32)


def noise_image(rng: np.random.Generator, base_rgb, size: int = 128, faces: int = 0, contrast: float = 0.18,
                hue_var: float = 0.35, speckle: float = 0.08, wavelengths=(2, 4, 8, 16, 32)) -> np.ndarray:
    """Tileable (size,size,3) uint8 image (or (faces,size,size,3) for a cube map): ``base_rgb`` (3 floats in
    [0,1]) modulated by noise at several wavelengths (texels).

    ``contrast`` is the luminance modulation, ``hue_var`` the share of it that varies per colour channel,
    ``speckle`` the amplitude of single-texel dots (fine features for high resolutions).
    """
    shape = (faces, size, size) if faces else (size, size)
    f = periodic_noise(rng, shape, wavelengths, 4)
    img = contrast * ((1 - hue_var) * f[..., :1] + hue_var * f[..., 1:])
    dots = rng.random((*shape, 1)).astype(np.float32)
    img += speckle * ((dots > 0.93).astype(np.float32) - (dots < 0.07).astype(np.float32))
    out = np.clip(np.asarray(base_rgb, np.float32) * (1.0 + img), 0.0, 1.0)
    return (out * 255.0 + 0.5).astype(np.uint8)


def add_material(spec: mujoco.MjSpec, name: str, rng: np.random.Generator, base_rgb, *, cube: bool = True,
                 texrepeat: float = 12.0, size: int = 128, **noise) -> str:
    """Add a textured material ``name`` to ``spec`` and return its name.

    cube: a cube texture (good on every primitive and mesh) or a 2D texture (planes, table top).
    texrepeat: texture repetitions per metre (``texuniform``): 12 -> one 128-texel tile per 8.3 cm.
    """
    if cube:
        data = noise_image(rng, base_rgb, size, faces=6, **noise).reshape(6 * size, size, 3)
        ttype = mujoco.mjtTexture.mjTEXTURE_CUBE
    else:
        data = noise_image(rng, base_rgb, size, **noise)
        ttype = mujoco.mjtTexture.mjTEXTURE_2D
    tex = spec.add_texture(name=f"{name}_tex", type=ttype, width=size, height=data.shape[0], nchannel=3)
    tex.data = np.ascontiguousarray(data).tobytes()
    mat = spec.add_material(name=name, texuniform=True, texrepeat=[texrepeat, texrepeat], specular=0.2,
                            shininess=0.2)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    return name


def random_colour(rng: np.random.Generator, saturation=(0.35, 0.8), value=(0.45, 0.9)) -> np.ndarray:
    """A random RGB colour (3,) in [0,1] from HSV ranges."""
    hsv = np.array([[[rng.uniform(0, 180), rng.uniform(*saturation) * 255, rng.uniform(*value) * 255]]], np.uint8)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0].astype(np.float64) / 255.0


def jitter_colour(rng: np.random.Generator, rgb, amount: float = 0.08) -> np.ndarray:
    """``rgb`` (3,) with a small random change per channel (clipped to [0,1])."""
    return np.clip(np.asarray(rgb, np.float64) + rng.uniform(-amount, amount, 3), 0.0, 1.0)
