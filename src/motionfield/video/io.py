"""Reading and writing RGBD videos: the project format, the authors' format, and a dispatcher.

Project format (one folder per video, written atomically; see ``video/README.md``)::

    <name>/meta.json     {"format": "motionfield-video", "version": 1, "name", "num_frames", "height", "width",
                          "rgb_format": "mp4"|"png", "objects": [...], "poses": [...], "has_depth_clean",
                          "boxes": [[x0,y0,x1,y1], ...] | null, "meta": {...}}
    <name>/camera.json   {"fx", "fy", "cx", "cy", "width", "height", "fps", "T_bc": 4x4 | null}
    <name>/rgb.mp4       H.264 (rgb_format mp4)   or   <name>/rgb/000000.png ... (rgb_format png)
    <name>/depth.npz     "depth": T,H,W uint16 millimetres, 0 = no measurement
    <name>/masks.npz     optional, one T,H,W bool array per object name
    <name>/gt.npz        optional, "T_co_<name>": T,4,4 float64 per posed object, "depth_clean": T,H,W float32 m

Authors' format (read as-is): ``<prefix>rgb.mp4``, ``<prefix>depth.npz`` ("depth", millimetres),
``<prefix>camera.npz`` (fx, fy, cx, cy), optional ``<prefix>bbox.npz`` ("bbox", N,4 first-frame boxes x0,y0,x1,y1),
where ``<prefix>`` is e.g. ``/data/clip03_``.

Every problem raises :class:`VideoFormatError` (or :class:`VideoFileMissingError`) naming the file.
"""
from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from motionfield.io import atomic_path, save_json, save_npz
from motionfield.video.errors import VideoFileMissingError, VideoFormatError
from motionfield.video.rgbio import read_rgb_mp4, read_rgb_png, write_rgb_mp4, write_rgb_png
from motionfield.video.types import Video

FORMAT_NAME = "motionfield-video"
FORMAT_VERSION = 1
RGB_CODECS = ("mp4", "png")
MIN_MAX_DEPTH_MM = 20.0        # a millimetre depth file whose largest reading is under 2 cm is not millimetres
MAX_DEPTH_MM = 65535.0         # uint16 range
POSE_PREFIX = "T_co_"
AUTHORS_SUFFIXES = {"rgb": "rgb.mp4", "depth": "depth.npz", "camera": "camera.npz", "bbox": "bbox.npz"}


# ----------------------------------------------------------------------------------------------- helpers
def depth_mm_to_metres(depth_mm: np.ndarray, path: str | os.PathLike) -> np.ndarray:
    """Validate a ``T,H,W`` millimetre depth array and convert it to float32 metres.

    Raises:
        VideoFormatError: wrong rank / dtype, NaN or inf, negative values, no valid pixel, or values that are
            clearly not millimetres (largest reading < 20 mm, i.e. metres, or > 65535 mm).
    """
    d = np.asarray(depth_mm)
    if d.ndim != 3:
        raise VideoFormatError(path, f"depth must be T,H,W, got shape {d.shape}")
    if not (np.issubdtype(d.dtype, np.integer) or np.issubdtype(d.dtype, np.floating)):
        raise VideoFormatError(path, f"depth must be an integer or float array, got dtype {d.dtype}")
    if np.issubdtype(d.dtype, np.floating):
        bad = int(np.count_nonzero(~np.isfinite(d)))
        if bad:
            raise VideoFormatError(path, f"depth has {bad} NaN/inf values")
    if d.size and d.min() < 0:
        raise VideoFormatError(path, f"depth has negative values (min {float(d.min())})")
    dmax = float(d.max()) if d.size else 0.0
    if dmax <= 0:
        raise VideoFormatError(path, "depth has no valid (non-zero) measurement")
    if dmax < MIN_MAX_DEPTH_MM:
        raise VideoFormatError(path, f"depth is not millimetres: largest value {dmax:g} < {MIN_MAX_DEPTH_MM:g} "
                                     "(looks like metres)")
    if dmax > MAX_DEPTH_MM:
        raise VideoFormatError(path, f"depth is not millimetres: largest value {dmax:g} > {MAX_DEPTH_MM:g}")
    return (d.astype(np.float32) * np.float32(1e-3)).astype(np.float32)


def depth_metres_to_mm(depth: np.ndarray, path: str | os.PathLike) -> np.ndarray:
    """Float metres ``T,H,W`` -> uint16 millimetres (rounded); rejects NaN/inf, negatives, > 65.535 m."""
    d = np.asarray(depth, dtype=np.float64)
    if not np.isfinite(d).all():
        raise VideoFormatError(path, f"depth has {int(np.count_nonzero(~np.isfinite(d)))} NaN/inf values")
    if d.size and d.min() < 0:
        raise VideoFormatError(path, f"depth has negative values (min {d.min():g} m)")
    if d.size and d.max() > MAX_DEPTH_MM / 1000.0:
        raise VideoFormatError(path, f"depth must be metres: largest value {d.max():g} > 65.535 "
                                     "(looks like millimetres)")
    return np.rint(d * 1000.0).astype(np.uint16)


def load_npz(path: str | os.PathLike, required: tuple[str, ...] = (), what: str = "file") -> dict[str, np.ndarray]:
    """Load every array of an ``.npz`` eagerly; missing file, corrupt archive or missing key -> one clear error."""
    path = Path(path)
    if not path.is_file():
        raise VideoFileMissingError(path, f"{what} not found")
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as err:
        raise VideoFormatError(path, f"corrupt {what} ({type(err).__name__}: {err})") from err
    missing = [k for k in required if k not in arrays]
    if missing:
        raise VideoFormatError(path, f"{what} lacks array(s) {missing} (has {sorted(arrays)})")
    return arrays


def _load_json(path: Path, what: str) -> dict[str, Any]:
    if not path.is_file():
        raise VideoFileMissingError(path, f"{what} not found")
    try:
        obj = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise VideoFormatError(path, f"corrupt {what} ({err})") from err
    if not isinstance(obj, dict):
        raise VideoFormatError(path, f"{what} must hold a JSON object")
    return obj


def _intrinsics(values: dict[str, Any], path: Path) -> np.ndarray:
    """``{fx, fy, cx, cy}`` (scalars or 1-element arrays) -> ``3,3`` K; missing or non-positive -> error."""
    missing = [k for k in ("fx", "fy", "cx", "cy") if k not in values]
    if missing:
        raise VideoFormatError(path, f"missing intrinsics {missing}")
    try:
        fx, fy, cx, cy = (float(np.asarray(values[k], dtype=np.float64).reshape(-1)[0])
                          for k in ("fx", "fy", "cx", "cy"))
    except (TypeError, ValueError, IndexError) as err:
        raise VideoFormatError(path, f"intrinsics are not numbers ({err})") from err
    if not all(np.isfinite([fx, fy, cx, cy])) or fx <= 0 or fy <= 0:
        raise VideoFormatError(path, f"invalid intrinsics fx={fx}, fy={fy}, cx={cx}, cy={cy}")
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=np.float64)


def _check_frames(rgb: np.ndarray, depth: np.ndarray, rgb_path: Path, depth_path: Path) -> None:
    if rgb.shape[0] != depth.shape[0]:
        raise VideoFormatError(depth_path, f"frame-count mismatch: depth has {depth.shape[0]} frames, "
                                           f"rgb {rgb_path.name} has {rgb.shape[0]}")
    if rgb.shape[1:3] != depth.shape[1:3]:
        raise VideoFormatError(depth_path, f"depth frames are {depth.shape[1]}x{depth.shape[2]} (HxW) but rgb "
                                           f"{rgb_path.name} frames are {rgb.shape[1]}x{rgb.shape[2]}")


def _check_boxes(boxes: Any, path: Path) -> np.ndarray:
    b = np.asarray(boxes, dtype=np.float64)
    if b.ndim == 1 and b.size == 4:
        b = b[None]
    if b.ndim != 2 or b.shape[1] != 4 or not np.isfinite(b).all():
        raise VideoFormatError(path, f"boxes must be finite N,4 (x0,y0,x1,y1), got shape {b.shape}")
    if np.any(b[:, 2] <= b[:, 0]) or np.any(b[:, 3] <= b[:, 1]):
        raise VideoFormatError(path, "boxes must satisfy x1 > x0 and y1 > y0")
    return b


# ------------------------------------------------------------------------------------------ project format
def write_video(video: Video, folder: str | os.PathLike, rgb_codec: str = "mp4", crf: int = 18) -> Path:
    """Write ``video`` as a project-format folder, atomically (nothing appears at ``folder`` on failure).

    Args:
        rgb_codec: ``"mp4"`` (H.264, lossy, ``crf`` controls quality) or ``"png"`` (lossless frames).
        crf: x264 constant rate factor for mp4 (18 = visually lossless).

    Depth is stored as uint16 millimetres (rounded: up to 0.5 mm quantisation); ``depth_clean`` and poses are
    stored exactly.
    """
    folder = Path(folder)
    if rgb_codec not in RGB_CODECS:
        raise ValueError(f"rgb_codec={rgb_codec!r}: must be one of {RGB_CODECS}")
    _check_writable(video, folder)
    depth_mm = depth_metres_to_mm(video.depth, folder / "depth.npz")
    with atomic_path(folder, is_dir=True) as tmp:
        if rgb_codec == "mp4":
            write_rgb_mp4(tmp / "rgb.mp4", video.rgb, video.fps, crf=crf)
        else:
            write_rgb_png(tmp / "rgb", video.rgb)
        save_npz(tmp / "depth.npz", depth=depth_mm)
        if video.masks:
            save_npz(tmp / "masks.npz", **{k: np.asarray(m, dtype=bool) for k, m in video.masks.items()})
        gt: dict[str, np.ndarray] = {POSE_PREFIX + k: np.asarray(p, np.float64) for k, p in video.poses.items()}
        if video.depth_clean is not None:
            gt["depth_clean"] = np.asarray(video.depth_clean, np.float32)
        if gt:
            save_npz(tmp / "gt.npz", **gt)
        h, w = video.hw
        save_json(tmp / "camera.json", {
            "fx": float(video.K[0, 0]), "fy": float(video.K[1, 1]), "cx": float(video.K[0, 2]),
            "cy": float(video.K[1, 2]), "width": w, "height": h, "fps": float(video.fps),
            "T_bc": None if video.T_bc is None else np.asarray(video.T_bc, np.float64).tolist()})
        save_json(tmp / "meta.json", {
            "format": FORMAT_NAME, "version": FORMAT_VERSION, "name": video.name, "num_frames": video.num_frames,
            "height": h, "width": w, "rgb_format": rgb_codec, "objects": sorted(video.masks),
            "poses": sorted(video.poses), "has_depth_clean": video.depth_clean is not None,
            "boxes": None if video.boxes is None else np.asarray(video.boxes, np.float64).tolist(),
            "meta": video.meta})
    return folder


def _check_writable(video: Video, folder: Path) -> None:
    t, h, w = video.rgb.shape[:3]
    if video.rgb.dtype != np.uint8:
        raise VideoFormatError(folder, f"rgb must be uint8, got {video.rgb.dtype}")
    if not (np.isfinite(video.fps) and video.fps > 0):
        raise VideoFormatError(folder, f"fps must be > 0, got {video.fps}")
    for name in [*video.masks, *video.poses]:
        if not name or "/" in name or name.startswith(".") or not name.isprintable():
            raise VideoFormatError(folder, f"object name {name!r} is not usable as an array key")
    for name, pose in video.poses.items():
        if np.asarray(pose).shape != (t, 4, 4):
            raise VideoFormatError(folder, f"pose {name!r} must be {t},4,4, got {np.asarray(pose).shape}")
    if video.depth_clean is not None and np.asarray(video.depth_clean).shape != (t, h, w):
        raise VideoFormatError(folder, f"depth_clean must be {t},{h},{w}, got {np.asarray(video.depth_clean).shape}")
    if video.T_bc is not None and np.asarray(video.T_bc).shape != (4, 4):
        raise VideoFormatError(folder, f"T_bc must be 4,4, got {np.asarray(video.T_bc).shape}")
    if video.boxes is not None:
        _check_boxes(video.boxes, folder)


def read_video(folder: str | os.PathLike) -> Video:
    """Read a project-format video folder written by :func:`write_video`."""
    folder = Path(folder)
    if not folder.is_dir():
        raise VideoFileMissingError(folder, "video folder not found")
    meta_path = folder / "meta.json"
    meta = _load_json(meta_path, "video metadata")
    if meta.get("format") != FORMAT_NAME:
        raise VideoFormatError(meta_path, f"not a {FORMAT_NAME} folder (format={meta.get('format')!r})")
    if meta.get("version") != FORMAT_VERSION:
        raise VideoFormatError(meta_path, f"unsupported format version {meta.get('version')!r} "
                                          f"(this reader knows {FORMAT_VERSION})")
    try:
        t, h, w = int(meta["num_frames"]), int(meta["height"]), int(meta["width"])
        rgb_format = str(meta["rgb_format"])
    except (KeyError, TypeError, ValueError) as err:
        raise VideoFormatError(meta_path, f"missing or invalid field ({err})") from err
    cam_path = folder / "camera.json"
    cam = _load_json(cam_path, "camera intrinsics")
    K = _intrinsics(cam, cam_path)
    fps = float(cam.get("fps", 0.0) or 0.0)
    if not fps > 0:
        raise VideoFormatError(cam_path, f"fps must be > 0, got {cam.get('fps')!r}")
    if (cam.get("width"), cam.get("height")) not in ((w, h), (None, None)):
        raise VideoFormatError(cam_path, f"camera size {cam.get('width')}x{cam.get('height')} != video {w}x{h}")

    rgb, rgb_path = _read_project_rgb(folder, rgb_format, t, meta_path)
    depth_path = folder / "depth.npz"
    depth = depth_mm_to_metres(load_npz(depth_path, ("depth",), "depth file")["depth"], depth_path)
    _check_frames(rgb, depth, rgb_path, depth_path)
    if rgb.shape[:3] != (t, h, w):
        raise VideoFormatError(rgb_path, f"rgb is {rgb.shape[:3]} but meta.json says {(t, h, w)}")

    masks = _read_named(folder / "masks.npz", list(meta.get("objects") or []), "mask file", "", (t, h, w))
    masks = {k: m.astype(bool) for k, m in masks.items()}
    gt_path = folder / "gt.npz"
    poses_names = list(meta.get("poses") or [])
    poses = _read_named(gt_path, poses_names, "ground-truth file", POSE_PREFIX, (t, 4, 4))
    depth_clean = None
    if meta.get("has_depth_clean"):
        dc = load_npz(gt_path, ("depth_clean",), "ground-truth file")["depth_clean"]
        if dc.shape != (t, h, w) or not np.isfinite(dc).all():
            raise VideoFormatError(gt_path, f"depth_clean must be finite {(t, h, w)}, got {dc.shape}")
        depth_clean = dc.astype(np.float32)
    T_bc = None if cam.get("T_bc") is None else np.asarray(cam["T_bc"], dtype=np.float64)
    if T_bc is not None and T_bc.shape != (4, 4):
        raise VideoFormatError(cam_path, f"T_bc must be 4x4, got shape {T_bc.shape}")
    boxes = None if meta.get("boxes") is None else _check_boxes(meta["boxes"], meta_path)
    return Video(rgb=rgb, depth=depth, K=K, fps=fps, name=str(meta.get("name") or folder.name), masks=masks,
                 boxes=boxes, poses={k: v.astype(np.float64) for k, v in poses.items()}, depth_clean=depth_clean,
                 T_bc=T_bc, meta=dict(meta.get("meta") or {}))


def _read_project_rgb(folder: Path, rgb_format: str, t: int, meta_path: Path) -> tuple[np.ndarray, Path]:
    if rgb_format == "mp4":
        path = folder / "rgb.mp4"
        return read_rgb_mp4(path)[0], path
    if rgb_format == "png":
        path = folder / "rgb"
        return read_rgb_png(path, t), path
    raise VideoFormatError(meta_path, f"rgb_format={rgb_format!r}: must be one of {RGB_CODECS}")


def _read_named(path: Path, names: list[str], what: str, prefix: str, shape: tuple[int, ...]) -> dict[str, np.ndarray]:
    if not names:
        return {}
    arrays = load_npz(path, tuple(prefix + n for n in names), what)
    out = {}
    for n in names:
        a = arrays[prefix + n]
        if a.shape != shape:
            raise VideoFormatError(path, f"{prefix + n!r} must have shape {shape}, got {a.shape}")
        if np.issubdtype(a.dtype, np.floating) and not np.isfinite(a).all():
            raise VideoFormatError(path, f"{prefix + n!r} has NaN/inf values")
        out[n] = a
    return out


# ------------------------------------------------------------------------------------------ authors' format
def authors_prefix(path_prefix_or_folder: str | os.PathLike) -> Path:
    """Resolve a folder, an ``XXX_rgb.mp4`` path, ``.../XXX_`` or ``.../XXX`` to the file prefix ``.../XXX_``.

    A folder must hold exactly one ``*rgb.mp4``.
    """
    p = Path(path_prefix_or_folder)
    if p.is_dir():
        hits = sorted(q for q in p.glob("*" + AUTHORS_SUFFIXES["rgb"]) if not q.name.startswith("."))
        if len(hits) != 1:
            raise (VideoFileMissingError if not hits else VideoFormatError)(
                p, f"expected exactly one *{AUTHORS_SUFFIXES['rgb']} in the folder, found {len(hits)}"
                   + (f": {[h.name for h in hits]}" if hits else ""))
        return hits[0].with_name(hits[0].name[: -len(AUTHORS_SUFFIXES["rgb"])])
    s = str(p)
    if s.endswith(AUTHORS_SUFFIXES["rgb"]):
        return Path(s[: -len(AUTHORS_SUFFIXES["rgb"])])
    for cand in (s, s + "_"):
        if Path(cand + AUTHORS_SUFFIXES["rgb"]).is_file():
            return Path(cand)
    raise VideoFileMissingError(s + AUTHORS_SUFFIXES["rgb"], "rgb video file not found (authors' format)")


def read_authors_video(path_prefix_or_folder: str | os.PathLike) -> Video:
    """Read the authors' format as-is (see the module docstring); boxes come from ``<prefix>bbox.npz`` if present."""
    prefix = authors_prefix(path_prefix_or_folder)
    paths = {k: Path(str(prefix) + suf) for k, suf in AUTHORS_SUFFIXES.items()}
    cam = load_npz(paths["camera"], (), "camera intrinsics file")
    K = _intrinsics(cam, paths["camera"])
    depth_raw = load_npz(paths["depth"], ("depth",), "depth file")["depth"]
    depth = depth_mm_to_metres(depth_raw, paths["depth"])
    rgb, fps = read_rgb_mp4(paths["rgb"])
    _check_frames(rgb, depth, paths["rgb"], paths["depth"])
    if not fps > 0:
        raise VideoFormatError(paths["rgb"], "rgb video carries no frame rate")
    boxes = None
    if paths["bbox"].exists():
        boxes = _check_boxes(load_npz(paths["bbox"], ("bbox",), "box file")["bbox"], paths["bbox"])
    name = prefix.name.rstrip("_-.") or prefix.parent.name
    return Video(rgb=rgb, depth=depth, K=K, fps=fps, name=name, boxes=boxes,
                 meta={"source_format": "authors", "source": str(prefix)})


# ------------------------------------------------------------------------------------------------ dispatch
def is_project_video(path: str | os.PathLike) -> bool:
    """True when ``path`` is a folder with a ``meta.json`` (a project-format video)."""
    p = Path(path)
    return p.is_dir() and (p / "meta.json").is_file()


def load_video(path: str | os.PathLike) -> Video:
    """Read a video in either format: a project folder (has ``meta.json``) or the authors' files."""
    p = Path(path)
    if is_project_video(p):
        return read_video(p)
    try:
        authors_prefix(p)
    except VideoFileMissingError:
        raise VideoFileMissingError(p, "not a video: expected a project-format folder (meta.json) or the authors' "
                                       "XXX_rgb.mp4 / XXX_depth.npz / XXX_camera.npz files") from None
    return read_authors_video(p)


def find_videos(root: str | os.PathLike) -> list[Path]:
    """Every video under ``root`` (sorted): ``root`` itself if it is one, else its project-format subfolders and
    the authors' ``<prefix>`` of each ``*rgb.mp4`` directly in it. Hidden entries (temporaries) are skipped."""
    root = Path(root)
    if not root.is_dir():
        raise VideoFileMissingError(root, "video folder not found")
    if is_project_video(root):
        return [root]
    found = [p for p in sorted(root.iterdir()) if not p.name.startswith(".") and is_project_video(p)]
    found += [q.with_name(q.name[: -len(AUTHORS_SUFFIXES["rgb"])])
              for q in sorted(root.glob("*" + AUTHORS_SUFFIXES["rgb"])) if not q.name.startswith(".")]
    return found
