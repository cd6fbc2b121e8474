"""RGB frame storage: H.264 mp4 (lossy, small) or a folder of PNG frames (lossless).

mp4 is written with libx264 through imageio-ffmpeg, ``-threads 1`` and bit-exact flags so the same frames give
the same bytes on every machine with the same ffmpeg build. Chroma is kept at full resolution (4:4:4) by
default: on fine colour texture 4:2:0 roughly doubles the RGB error for ~10% less size, and these files are
data, not previews. 4:2:0 (``pix_fmt="yuv420p"``) needs even sizes; odd sizes fall back to 4:4:4.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from motionfield.video.errors import VideoFileMissingError, VideoFormatError

PNG_PATTERN = "{:06d}.png"


def write_rgb_mp4(path: str | os.PathLike, rgb: np.ndarray, fps: float, crf: int = 18,
                  preset: str = "medium", pix_fmt: str = "yuv444p") -> None:
    """Encode ``T,H,W,3`` uint8 RGB frames to an H.264 mp4 at ``path`` (not atomic by itself).

    Args:
        crf: x264 constant rate factor (0 = lossless luma, 18 = visually lossless, 23 = x264 default).
        preset: x264 speed/size preset.
        pix_fmt: ``yuv444p`` (full chroma) or ``yuv420p`` (smaller, what cameras and players use).
    """
    import imageio_ffmpeg

    t, h, w, _ = rgb.shape
    if pix_fmt not in ("yuv444p", "yuv420p"):
        raise ValueError(f"pix_fmt={pix_fmt!r}: must be yuv444p or yuv420p")
    if h % 2 or w % 2:
        pix_fmt = "yuv444p"
    gen = imageio_ffmpeg.write_frames(
        str(path), (w, h), fps=float(fps), codec="libx264", quality=None, pix_fmt_in="rgb24",
        pix_fmt_out=pix_fmt, macro_block_size=1, ffmpeg_log_level="error",
        output_params=["-crf", str(int(crf)), "-preset", preset, "-threads", "1",
                       "-fflags", "+bitexact", "-flags:v", "+bitexact", "-map_metadata", "-1"],
    )
    gen.send(None)
    try:
        for frame in rgb:
            gen.send(np.ascontiguousarray(frame, dtype=np.uint8))
    finally:
        gen.close()


def read_rgb_mp4(path: str | os.PathLike) -> tuple[np.ndarray, float]:
    """Decode a video file to ``(T,H,W,3) uint8`` RGB and its fps.

    Raises:
        VideoFileMissingError: the file does not exist.
        VideoFormatError: ffmpeg cannot decode it or it holds no frames.
    """
    import imageio_ffmpeg

    path = Path(path)
    if not path.is_file():
        raise VideoFileMissingError(path, "rgb video file not found")
    try:
        reader = imageio_ffmpeg.read_frames(str(path), pix_fmt="rgb24")
        meta = next(reader)
        w, h = meta["size"]
        frames = [np.frombuffer(buf, np.uint8).reshape(h, w, 3) for buf in reader]
    except (OSError, RuntimeError, ValueError, StopIteration, KeyError) as err:
        raise VideoFormatError(path, f"cannot decode rgb video ({type(err).__name__}: "
                                     f"{str(err).splitlines()[0] if str(err) else ''})") from err
    if not frames:
        raise VideoFormatError(path, "rgb video holds no frames")
    fps = float(meta.get("fps") or 0.0)
    return np.stack(frames), fps


def write_rgb_png(folder: str | os.PathLike, rgb: np.ndarray) -> None:
    """Write ``T,H,W,3`` uint8 RGB frames as ``folder/000000.png ...`` (lossless)."""
    import cv2

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for i, frame in enumerate(rgb):
        path = folder / PNG_PATTERN.format(i)
        if not cv2.imwrite(str(path), np.ascontiguousarray(frame[..., ::-1])):
            raise VideoFormatError(path, "OpenCV could not write the PNG frame")


def read_rgb_png(folder: str | os.PathLike, num_frames: int) -> np.ndarray:
    """Read ``num_frames`` PNG frames written by :func:`write_rgb_png` -> ``T,H,W,3`` uint8 RGB."""
    import cv2

    folder = Path(folder)
    if not folder.is_dir():
        raise VideoFileMissingError(folder, "rgb frame folder not found")
    frames = []
    for i in range(num_frames):
        path = folder / PNG_PATTERN.format(i)
        if not path.is_file():
            raise VideoFileMissingError(path, f"PNG frame {i} of {num_frames} not found")
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise VideoFormatError(path, "corrupt PNG frame (OpenCV cannot decode it)")
        frames.append(img[..., ::-1])
    shapes = {f.shape for f in frames}
    if len(shapes) != 1:
        raise VideoFormatError(folder, f"PNG frames differ in size: {sorted(shapes)}")
    return np.ascontiguousarray(np.stack(frames))
