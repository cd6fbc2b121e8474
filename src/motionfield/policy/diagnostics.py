"""Diagnostics of policy labels and trained policies: ``python -m motionfield.policy.diagnostics``.

What a policy learns is the rigid motion of each labeled frame as it sees it (its view, its horizon). Two
questions come up when a policy does not do a task, and each has a command:

- ``labels``: how close is a label set (``estimator``, ``direct``) to the simulator's (``oracle``) on the same
  demos? Per frame, the Kabsch fit to the labeled pixels (:func:`frame_twists`): the turn about the world's
  vertical (yaw), the tilt (the rotation about the horizontal axes), the centroid's translation;
  :func:`compare_labels` gives the yaw gain and sign agreement on the reference's turning frames and the errors
  of every part. Label sets that label different frames (the direct method drops fast ones, the estimator's
  rigid fallback those with few tracks) must be compared on the same frames: ``--within F`` keeps the frames
  label set ``F`` also labels, ``--without F`` those it does not.
- ``policy``: does a trained policy turn the object as its labels do, on the frames it was trained on and on its
  held-out ones? :func:`policy_fit` reruns the training's validation (``policy.train.validate``) on its own
  train / val split (rebuilt from the labels it was trained on, checked against the checkpoint).

Both take ``--span A:B``: only the frames in that part of each demo (fractions of the demo's frames the policy
sees, each counted at its middle: :func:`span_mask`; e.g. ``0:0.5`` is the first half, where the track demo lifts
the pen and carries it to the cable), to tell which phase of a skill the labels or the policy get wrong.

Both print ``name: value unit`` lines and, with ``--json``, write the figures to a file.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from motionfield.policy.data import FrameSet

#: frames whose label turns by more than this (deg) about the vertical "turn": ``val/yaw_gain``,
#: ``policy.train.turn_oversample``
YAWING_DEG = 3.0
#: frames whose reference label turns by less than this are "still" (deg)
STILL_DEG = 1.0


def frame_twists(fs: FrameSet, batch_size: int = 256) -> dict[str, np.ndarray]:
    """Each frame's labeled rigid motion: the Kabsch fit of its labeled pixels' motion (at the label's depth).

    Returns ``yaw_deg`` (N, signed rotation about the world's vertical ``fs.up``), ``tilt_deg`` (N,3 the rest of
    the rotation vector, camera frame), ``translation_mm`` (N,3 the motion of the labeled pixels' centroid) and
    ``pixels`` (N labeled pixels); frames with fewer than 3 labeled pixels get zeros.
    """
    from motionfield.geometry.batched import rotation_log, unproject_pixels, weighted_kabsch

    out: dict[str, list[np.ndarray]] = {"yaw_deg": [], "tilt_deg": [], "translation_mm": [], "pixels": []}
    for s in range(0, len(fs), batch_size):
        sl = slice(s, s + batch_size)
        field = torch.from_numpy(fs.field[sl]).double()
        w = torch.from_numpy(fs.valid[sl]).double().reshape(field.shape[0], -1)
        B = field.shape[0]
        P0 = unproject_pixels(field[:, 0], torch.from_numpy(fs.K[sl]).double()).reshape(B, 3, -1).transpose(1, 2)
        R, t = weighted_kabsch(P0, P0 + field[:, 1:].reshape(B, 3, -1).transpose(1, 2), w)
        c = (P0 * w[..., None]).sum(1) / w.sum(1, keepdim=True).clamp_min(1.0)
        ok = (w.sum(1) >= 3).double()[:, None]
        rv = rotation_log(R) * ok
        up = torch.from_numpy(fs.up[sl]).double()
        yaw = (rv * up).sum(1)
        out["yaw_deg"].append(np.degrees(yaw.numpy()))
        out["tilt_deg"].append(np.degrees((rv - yaw[:, None] * up).numpy()))
        out["translation_mm"].append((((R @ c[..., None])[..., 0] + t - c) * ok).numpy() * 1000.0)
        out["pixels"].append(w.sum(1).numpy())
    shapes = {"tilt_deg": (0, 3), "translation_mm": (0, 3)}
    return {k: np.concatenate(v) if v else np.zeros(shapes.get(k, (0,))) for k, v in out.items()}


def span_mask(fs: FrameSet, span: tuple[float, float]) -> np.ndarray:
    """(N,) bool: the frames within ``span = (lo, hi)`` of their demo, as fractions of its frames in ``fs`` (those
    the policy trains on: labeled, after the horizon): frame ``i`` of ``n`` (in frame order) counts at
    ``(i + 0.5) / n`` and is kept when that lies in ``[lo, hi)``."""
    lo, hi = _check_span(*span)
    keep = np.zeros(len(fs), bool)
    for v in np.unique(fs.video):
        idx = np.flatnonzero(fs.video == v)
        idx = idx[np.argsort(fs.frame[idx], kind="stable")]
        pos = (np.arange(idx.size) + 0.5) / idx.size
        keep[idx] = (pos >= lo) & (pos < hi)
    return keep


def _check_span(lo: float, hi: float) -> tuple[float, float]:
    if not 0.0 <= lo < min(hi, 1.0):
        raise ValueError(f"--span {lo}:{hi}: must be 0 <= A < B and A < 1 (fractions of each demo, e.g. 0:0.5)")
    return lo, hi


def parse_span(text: str) -> tuple[float, float]:
    """``"A:B"`` -> ``(A, B)`` for :func:`span_mask` (argparse type: a bad span fails before anything loads)."""
    try:
        return _check_span(*(float(x) for x in text.split(":")))
    except (ValueError, TypeError) as err:
        raise argparse.ArgumentTypeError(f"{text!r}: expected A:B, two fractions of each demo with 0 <= A < B and "
                                         f"A < 1, e.g. 0:0.5 ({err})")


def _frame_keys(fs: FrameSet) -> list[tuple[str, int]]:
    return [(fs.names[int(v)], int(f)) for v, f in zip(fs.video, fs.frame)]


def _gain(ref: np.ndarray, other: np.ndarray) -> float:
    """Least-squares gain of ``other`` on ``ref`` (1 = the same amount, 0 = none, < 0 = the other way)."""
    den = float(np.sum(ref * ref))
    return float(np.sum(ref * other) / den) if den > 0 else float("nan")


def compare_labels(ref: FrameSet, other: FrameSet, frames: set[tuple[str, int]] | None = None) -> dict[str, float]:
    """The rigid motion of ``other``'s labels against ``ref``'s (e.g. the simulator's) on the frames both label
    (matched by video name and frame; both built with the same policy config). ``frames`` (optional, keys
    ``(video name, frame)``): only these reference frames count, e.g. those a third label set also labels, so that
    several label sets are compared on the same frames (CLI ``--within`` / ``--without``).

    Keys: ``frames_reference`` / ``frames_other`` / ``frames_common``; on the reference's turning frames (|yaw|
    > :data:`YAWING_DEG`): ``turning_frames``, ``yaw_gain`` (least squares), ``yaw_sign_agreement``; on every common
    frame: ``yaw_err_deg`` (mean |difference|), ``yaw_reference_deg`` (mean |yaw|), ``tilt_err_deg`` (mean norm
    of the tilt difference), ``tilt_reference_deg`` / ``tilt_other_deg`` (mean tilt norm), ``translation_err_mm``
    (mean / ``_median``), ``translation_gain`` and its parts along the world's vertical and across it
    (``translation_gain_vertical`` / ``_horizontal``: a lift against a carry; the vertical is ``ref.up``, the
    optical axis for videos without a camera pose, and a gain is NaN where the reference has no such motion),
    ``pixels_reference`` / ``pixels_other`` (mean labeled pixels);
    ``still_yaw_deg``: the other's mean |yaw| on the reference's still frames (|yaw| < :data:`STILL_DEG`).
    What the other leaves out (frames it does not label, e.g. the direct method's when too few tracks survive the
    horizon): ``missing_frames``, ``missing_turning_frames``, and the reference's own motion on them against the
    common frames, ``speed_missing_mm`` / ``speed_reference_mm`` (mean norm of the centroid translation) and
    ``yaw_missing_deg`` (mean |yaw|; NaN without missing frames): a label set that drops the fast frames teaches a
    policy to move slowly.
    """
    if frames is not None:
        ref = ref.subset(np.asarray([k in frames for k in _frame_keys(ref)], bool))
        if not len(ref):
            raise ValueError("no reference frame is in the frames asked for (--within / --without / --span)")
    tr, to = frame_twists(ref), frame_twists(other)
    kr, ko = _frame_keys(ref), _frame_keys(other)
    io = {k: i for i, k in enumerate(ko)}
    pairs = [(i, io[k]) for i, k in enumerate(kr) if k in io]
    if not pairs:
        raise ValueError("the two label sets share no frame (same demos? same policy view?)")
    a, b = (np.asarray(x, np.int64) for x in zip(*pairs))
    yr, yo = tr["yaw_deg"][a], to["yaw_deg"][b]
    Tr, To = tr["tilt_deg"][a], to["tilt_deg"][b]
    vr, vo = tr["translation_mm"][a], to["translation_mm"][b]
    up = ref.up[a]
    zr, zo = (np.sum(v * up, axis=1, keepdims=True) * up for v in (vr, vo))     # along the vertical
    turning, still = np.abs(yr) > YAWING_DEG, np.abs(yr) < STILL_DEG
    dv = np.linalg.norm(vr - vo, axis=1)
    nan = float("nan")
    gone = np.setdiff1d(np.arange(len(kr)), a)                  # reference frames the other does not label
    speed_gone = np.linalg.norm(tr["translation_mm"][gone], axis=1)
    yaw_gone = np.abs(tr["yaw_deg"][gone])
    return {
        "frames_reference": float(len(kr)), "frames_other": float(len(ko)), "frames_common": float(len(pairs)),
        "turning_frames": float(turning.sum()),
        "yaw_gain": _gain(yr[turning], yo[turning]) if turning.any() else nan,
        "yaw_sign_agreement": float(np.mean(np.sign(yr[turning]) == np.sign(yo[turning]))) if turning.any() else nan,
        "yaw_err_deg": float(np.abs(yr - yo).mean()), "yaw_reference_deg": float(np.abs(yr).mean()),
        "still_yaw_deg": float(np.abs(yo[still]).mean()) if still.any() else nan,
        "tilt_err_deg": float(np.linalg.norm(Tr - To, axis=1).mean()),
        "tilt_reference_deg": float(np.linalg.norm(Tr, axis=1).mean()),
        "tilt_other_deg": float(np.linalg.norm(To, axis=1).mean()),
        "translation_err_mm": float(dv.mean()), "translation_err_median_mm": float(np.median(dv)),
        "translation_gain": _gain(vr.ravel(), vo.ravel()),
        "translation_gain_vertical": _gain(zr.ravel(), zo.ravel()),
        "translation_gain_horizontal": _gain((vr - zr).ravel(), (vo - zo).ravel()),
        "pixels_reference": float(tr["pixels"][a].mean()), "pixels_other": float(to["pixels"][b].mean()),
        "missing_frames": float(gone.size), "missing_turning_frames": float((yaw_gone > YAWING_DEG).sum()),
        "speed_reference_mm": float(np.linalg.norm(vr, axis=1).mean()),
        "speed_missing_mm": float(speed_gone.mean()) if gone.size else nan,
        "yaw_missing_deg": float(yaw_gone.mean()) if gone.size else nan,
    }


def policy_fit(checkpoint: str | Path, labels_dir: str | Path, max_train_frames: int = 600,
               batch_size: int = 0, span: tuple[float, float] | None = None) -> dict[str, float]:
    """A trained policy's validation figures (``policy.train.validate``: motion EPE, direction cosine, yaw gain /
    error on the turning frames, ...) on ``max_train_frames`` evenly spaced frames of its own training split
    (``train/...``, unaugmented) and on every frame of its validation split (``val/...``; the training run itself
    validates on at most ``policy.train.val_max_frames``). ``batch_size`` 0 = the training's
    ``val_batch_size`` (a diffusion head draws its noise per batch). ``span``: only the frames in that part of
    each demo (:func:`span_mask`), on both splits.

    Besides the validation's figures, ``{split}/rigid_*``: the rigid motion of the predicted field against the
    labels' (:func:`compare_labels` with the labels as the reference and the prediction, at the labels' depth, as
    the other): ``translation_gain`` (and ``_vertical`` / ``_horizontal``), ``translation_err_mm``,
    ``speed_reference_mm`` (the labels'), ``tilt_err_deg``, ``tilt_reference_deg`` / ``tilt_other_deg``.

    ``labels_dir`` must hold the labels the policy was trained on: its manifest's hash (videos, stride, labeler;
    not the label content) is checked against the checkpoint's, and the split rebuilt from the checkpoint's seed
    against its validation videos.
    """
    from motionfield.label.dataset import open_labels
    from motionfield.policy.data import FrameBatcher, evenly_spaced
    from motionfield.policy.pipeline import load_framesets, manifest_digest
    from motionfield.policy.policy import Policy
    from motionfield.policy.train import validate

    policy = Policy.load(checkpoint)
    meta, root = policy.meta, Path(labels_dir)
    manifest, _ = open_labels(root)
    digest = manifest_digest(manifest)
    if meta.get("labels_manifest") not in (None, digest):
        raise ValueError(f"{root}: not the labels policy {checkpoint} was trained on (manifest {digest}, "
                         f"the checkpoint's {meta.get('labels_manifest')})")
    seed = int(meta.get("seed", 0))
    batch_size = batch_size or policy.cfg.train.val_batch_size
    train_fs, val_fs, _ = load_framesets(policy.cfg, root, seed)
    if "val_videos" in meta and list(val_fs.names) != list(meta["val_videos"]):
        raise ValueError(f"{root}: the validation split rebuilt with seed {seed} is not the checkpoint's")
    if span is not None:
        train_fs, val_fs = (fs.subset(span_mask(fs, span)) for fs in (train_fs, val_fs))
        if not len(train_fs) + len(val_fs):
            raise ValueError(f"{root}: no frame in --span {span[0]}:{span[1]}")
    out: dict[str, float] = {}
    for split, fs, idx in (("train", train_fs, evenly_spaced(len(train_fs), max_train_frames)),
                           ("val", val_fs, np.arange(len(val_fs)))):
        if len(idx) == 0:
            continue
        batcher = FrameBatcher(fs, policy.cfg.intrinsics_map, policy.norm.f_ref)
        metrics, pred = validate(policy.model, batcher, idx, batch_size, seed)
        out.update({f"{split}/{k.split('/', 1)[1]}": v for k, v in metrics.items()})
        sub = fs.subset(idx)
        field = sub.field.copy()
        field[:, 1:] = pred[:, 1:]                        # the predicted motion at the labels' depth
        rigid = compare_labels(sub, dataclasses.replace(sub, field=field))
        out.update({f"{split}/rigid_{k}": rigid[k] for k in _RIGID_KEYS})
    return out


#: :func:`compare_labels` figures :func:`policy_fit` reports for the predicted motion against the labels'
_RIGID_KEYS = ("translation_gain", "translation_gain_vertical", "translation_gain_horizontal", "translation_err_mm",
               "speed_reference_mm", "tilt_err_deg", "tilt_reference_deg", "tilt_other_deg")

_UNITS = {"_deg": "deg", "_mm": "mm", "frames": "frames", "pixels": "px"}


def _unit(key: str) -> str:
    return next((u for part, u in _UNITS.items() if part in key), "")


def print_figures(figures: dict[str, float], file=None) -> None:
    """One ``name: value unit`` line per figure (on stdout by default)."""
    for k, v in figures.items():
        print(f"{k}: {v:.4g} {_unit(k)}".rstrip(), file=file or sys.stdout)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m motionfield.policy.diagnostics", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    lab = sub.add_parser("labels", help="a label set's rigid motion against a reference label set's")
    lab.add_argument("reference", help="labels folder, e.g. data/labels/rotate/oracle")
    lab.add_argument("other", help="labels folder of the same demos, e.g. data/labels/rotate/estimator")
    lab.add_argument("--within", action="append", default=[], metavar="FOLDER",
                     help="only the frames this label set also labels (repeatable): compare several label sets on "
                          "the same frames")
    lab.add_argument("--without", action="append", default=[], metavar="FOLDER",
                     help="only the frames this label set does not label (repeatable), e.g. the fast frames the "
                          "direct method loses")
    lab.add_argument("overrides", nargs="*", help="config overrides of the policy's view / horizon "
                                                  "(e.g. policy.horizon=1)")
    pol = sub.add_parser("policy", help="a trained policy's fit on its own train / val split")
    pol.add_argument("checkpoint", help="policy.pt or its folder")
    pol.add_argument("labels", help="the labels folder it was trained on")
    pol.add_argument("--train-frames", type=int, default=600, help="evenly spaced training frames (default 600)")
    for sp in (lab, pol):
        sp.add_argument("--span", type=parse_span, metavar="A:B",
                        help="only the frames in this part of each demo (fractions of its frames the policy sees: "
                             "labeled, after the horizon; for labels, the reference's), e.g. 0:0.5 the first half")
        sp.add_argument("--json", help="also write the figures to this JSON file")
    args, extra = p.parse_known_args(argv)
    if args.cmd == "labels":  # overrides may also follow --within / --without
        args.overrides += [x for x in extra if "=" in x and not x.startswith("-")]
        extra = [x for x in extra if x not in args.overrides]
    if extra:
        p.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        figures = _labels(args) if args.cmd == "labels" else policy_fit(args.checkpoint, args.labels,
                                                                       args.train_frames, span=args.span)
        if args.json:
            from motionfield.io import save_json

            save_json(Path(args.json), {k: (None if v != v else v) for k, v in figures.items()})  # NaN -> null
    except (ValueError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    print_figures(figures)
    return 0


def _labels(args: argparse.Namespace) -> dict[str, float]:
    """The ``labels`` command: both folders framed by the policy config (+ overrides), then compared."""
    from motionfield.config import load
    from motionfield.label.dataset import open_labels
    from motionfield.policy.data import build_frameset

    pcfg = load(args.overrides).policy.effective()
    folders = [args.reference, args.other, *args.within, *args.without]
    sets, stride0 = [], None
    for folder in folders:
        manifest, videos = open_labels(Path(folder))
        stride = int(manifest.get("stride", 1))
        stride0 = stride if stride0 is None else stride0
        if stride != stride0:  # checked before the frames are built
            raise ValueError(f"{folder}: labels of stride {stride}, the reference's are {stride0} "
                             "(the horizons would differ)")
        sets.append(build_frameset(videos, pcfg, stride))
    frames = None
    if args.within or args.without or args.span:
        frames = set(_frame_keys(sets[0] if args.span is None else sets[0].subset(span_mask(sets[0], args.span))))
        for fs in sets[2:2 + len(args.within)]:
            frames &= set(_frame_keys(fs))
        for fs in sets[2 + len(args.within):]:
            frames -= set(_frame_keys(fs))
    return compare_labels(sets[0], sets[1], frames)


if __name__ == "__main__":
    sys.exit(main())
