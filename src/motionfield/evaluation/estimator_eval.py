"""Stage ``eval_estimator``: the learned estimator against the direct method (paper sec. 5.1, Figure 6).

Measures
- synthetic test split (unseen families, fresh draws of the estimator's noise model): depth MAE / RMSE and motion
  EPE (mm) on the object mask; the direct method lifts the same noisy observation (noisy depth0, noisy depth1 =
  depth0 + dz, noisy pixel flow) with General Flow's filters and is scored on the pixels it defines;
- waving set (robot gripper waving objects, the simulator's realistic sensor, a real tracker on the rendered
  RGB, the simulator's masks): per frame pair t -> t + stride, RANSAC + Kabsch on each method's motion field,
  errors in the gripper frame: translation squared error (mm^2; its mean is the "translation MSE") and rotation
  ``||R - R_gt||_F``, mean and median, per object; both methods see the very same tracks;
- robustness: Gaussian depth noise of increasing std added to the waving depth (then lifted into dz), both methods;
- intrinsics-map ablation: the same measures for estimators trained with each ``estimator.intrinsics_map``.

Outputs: ``eval_estimator.metrics_file`` (DVC metrics), ``eval_estimator.plots_dir`` (CSV tables + PNG figures,
DVC plots), the same figures, a direct-vs-estimator picture and mp4 in MLflow.
"""
from __future__ import annotations

import dataclasses
import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from motionfield.evaluation.estimator_config import EvalEstimatorConfig, FitConfig, WavingEvalConfig
from motionfield.evaluation.stats import reduction_interval
from motionfield.geometry import (conjugate, invert, pixel_grid, project, ransac_kabsch_or_none, rotation_error_fro,
                                  so3_log, unproject)
from motionfield.geometry.align import align_to_depth
from motionfield.label.estimator_labeler import EstimatorLabeler, EstimatorLabelerConfig
from motionfield.label.labelers import (DirectConfig, DirectLabeler, Labeler, MotionFieldLabel, OracleLabeler,
                                       gt_object_motion)
from motionfield.label.lifting import lift_tracks
from motionfield.label.pipeline import frame_pairs, label_pairs
from motionfield.label.sampling import sample_object_points
from motionfield.label.trackers import Tracker, Tracks, build_tracker
from motionfield.video import find_videos, load_video
from motionfield.video.types import Video

log = logging.getLogger(__name__)
METHODS = ("direct", "estimator")


# ------------------------------------------------------------------------------------------------ helpers
def error_stats(err: np.ndarray, prefix: str, scale: float = 1000.0) -> dict[str, float]:
    """``{prefix}_mean, _median, _rmse`` of absolute errors ``err`` (metres) in mm (``scale``)."""
    e = np.asarray(err, np.float64) * scale
    if e.size == 0:
        return {f"{prefix}_mean": float("nan"), f"{prefix}_median": float("nan"), f"{prefix}_rmse": float("nan")}
    return {f"{prefix}_mean": float(e.mean()), f"{prefix}_median": float(np.median(e)),
            f"{prefix}_rmse": float(np.sqrt(np.mean(e ** 2)))}


def direct_lift(depth: np.ndarray, flow: np.ndarray, valid: np.ndarray, K: np.ndarray, max_abs_dz: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """The direct method on a rasterised observation of one sample.

    Args:
        depth: ``H,W`` noisy depth0 (m, 0 = hole). flow: ``3,H,W`` (du px, dv px, dz m), dz = noisy depth1 - depth0.
        valid: ``H,W`` bool tracks. K: ``3,3``. max_abs_dz: General Flow's ``|dz|`` filter (m).

    Returns:
        motion ``3,H,W`` (m) = unproject(u + du, v + dv, depth + dz) - unproject(u, v, depth), and the ``H,W``
        bool pixels where it is defined (track valid, both depths > 0, ``|dz| <= max_abs_dz``).
    """
    h, w = depth.shape
    z1 = depth + flow[2]
    ok = valid & (depth > 0) & (z1 > 0) & (np.abs(flow[2]) <= max_abs_dz)
    uv = pixel_grid(h, w)
    P0 = unproject(uv, depth.astype(np.float64), K)
    P1 = unproject(uv + np.moveaxis(flow[:2], 0, -1), z1.astype(np.float64), K)
    motion = np.where(ok[..., None], P1 - P0, 0.0)
    return np.moveaxis(motion, -1, 0).astype(np.float32), ok


# ---------------------------------------------------------------------------------------- synthetic split
def synthetic_test_set(source: Sequence[dict], cfg: Any, seed: int) -> Any:
    """The synthetic test samples with fresh noise from the estimator config ``cfg``'s noise model
    (``EstimatorDataset`` stream ``test``), every sample noised: the clean fraction a checkpoint was trained with
    (``augment.clean_prob``) is a training choice, so it does not change the test."""
    from motionfield.estimator.data import EstimatorDataset

    full_noise = dataclasses.replace(cfg, augment=dataclasses.replace(cfg.augment, clean_prob=0.0))
    return EstimatorDataset(source, full_noise, seed, stream="test", fixed_epoch=0)


def synthetic_eval(model: Any, source: Sequence[dict], seed: int, batch_size: int, max_abs_dz: float,
                   progress: Callable = lambda it, **kw: it) -> dict[str, dict[str, float]]:
    """Depth / motion errors (mm) of the estimator and the direct method on ``source`` samples with fresh noise
    drawn from the estimator's own noise model, every sample noised (:func:`synthetic_test_set`)."""
    ds = synthetic_test_set(source, model.cfg, seed)
    acc = {k: [] for k in ("est_depth", "est_motion", "dir_depth", "dir_motion", "est_on_dir_motion")}
    cover = {"mask": 0, "dir_depth": 0, "dir_motion": 0}
    for s in progress(range(0, len(ds), batch_size), desc="synthetic", total=-(-len(ds) // batch_size)):
        items = [ds[i] for i in range(s, min(s + batch_size, len(ds)))]
        st = {k: np.stack([it[k] for it in items]) for k in ("depth", "flow", "mask", "valid", "K", "gt_depth",
                                                            "gt_motion")}
        fd, fm = model.predict_batch(st["depth"], st["flow"], st["mask"], st["K"], st["valid"])
        for i in range(len(items)):
            m = st["mask"][i]
            gd, gm = st["gt_depth"][i], st["gt_motion"][i]
            acc["est_depth"].append(np.abs(fd[i] - gd)[m])
            acc["est_motion"].append(np.linalg.norm(fm[i] - gm, axis=0)[m])
            dd = m & (st["depth"][i] > 0)
            acc["dir_depth"].append(np.abs(st["depth"][i] - gd)[dd])
            mo, ok = direct_lift(st["depth"][i], st["flow"][i], st["valid"][i] & m, st["K"][i], max_abs_dz)
            acc["dir_motion"].append(np.linalg.norm(mo - gm, axis=0)[ok])
            acc["est_on_dir_motion"].append(np.linalg.norm(fm[i] - gm, axis=0)[ok])
            cover["mask"] += int(m.sum())
            cover["dir_depth"] += int(dd.sum())
            cover["dir_motion"] += int(ok.sum())
    cat = {k: np.concatenate(v) if v else np.zeros(0) for k, v in acc.items()}
    est = {**error_stats(cat["est_depth"], "depth_mm"), **error_stats(cat["est_motion"], "motion_epe_mm"),
           **{f"{k}_on_direct_pixels": v for k, v in error_stats(cat["est_on_dir_motion"], "motion_epe_mm").items()},
           "depth_coverage": 1.0, "motion_coverage": 1.0}
    n = max(cover["mask"], 1)
    dire = {**error_stats(cat["dir_depth"], "depth_mm"), **error_stats(cat["dir_motion"], "motion_epe_mm"),
            "depth_coverage": cover["dir_depth"] / n, "motion_coverage": cover["dir_motion"] / n}
    return {"estimator": est, "direct": dire, "samples": {"count": float(len(ds))}}


# ---------------------------------------------------------------------------------------------- waving set
@dataclass
class WavingPair:
    """One evaluated frame pair with its tracks (shared by every method)."""

    video: int
    t: int
    t2: int
    mask: np.ndarray
    tracks: Tracks
    truth: MotionFieldLabel | None = None  # the simulator's field (videos with clean depth), computed once


@dataclass
class WavingVideo:
    video: Video
    object_name: str
    pairs: list[WavingPair]


def object_name(video: Video) -> str:
    """The waved object's name for per-object tables (``meta`` ``object_family`` / ``object`` / ``shape``, else
    the video name)."""
    for k in ("object_family", "object", "object_name", "shape"):
        v = video.meta.get(k)
        if isinstance(v, str) and v:
            return v
        if isinstance(v, dict) and isinstance(v.get("name", v.get("shape")), str):
            return v.get("name", v.get("shape"))
    return video.name


def load_waving(root: Path, wc: WavingEvalConfig, tracker: Tracker, seed: int,
                progress: Callable = lambda it, **kw: it) -> list[WavingVideo]:
    """Read the waving videos, choose their frame pairs and track each pair once (dense eroded-mask points)."""
    paths = find_videos(root)
    if not paths:
        raise FileNotFoundError(f"{root}: no waving videos (run `dvc repro record_waving`)")
    if wc.max_videos:
        paths = paths[:wc.max_videos]
    out = []
    for vi, p in enumerate(progress(paths, desc="waving: track", total=len(paths))):
        v = load_video(p)
        if wc.object not in v.masks or wc.object not in v.poses:
            raise ValueError(f"{p}: a waving video needs the mask and ground-truth pose of {wc.object!r} "
                             f"(masks {sorted(v.masks)}, poses {sorted(v.poses)})")
        m = v.masks[wc.object]
        frames, _ = frame_pairs(m, wc.stride, wc.frame_step, wc.max_frames, wc.min_mask_pixels)
        rng = np.random.default_rng([seed, vi])
        oracle = OracleLabeler() if v.depth_clean is not None else None
        pairs = [WavingPair(vi, t, t + wc.stride, m[t],
                            tracker.track(v.rgb[t:t + wc.stride + 1], sample_object_points(m[t], rng, wc.sampling),
                                          m[t:t + wc.stride + 1]),
                            None if oracle is None else oracle.label(v, t, t + wc.stride, m[t], None, obj=wc.object))
                 for t in frames]
        out.append(WavingVideo(video=v, object_name=object_name(v), pairs=pairs))
    return out


def exact_tracks(pair: WavingPair, K: np.ndarray) -> Tracks:
    """The pair's tracks with their frame-t2 ends where the simulator's field takes each start point (the
    tracker's error removed; the same start points and the same tracks: valid where the tracker kept the track and
    the simulator's field is defined). Needs ``pair.truth``."""
    if pair.truth is None:
        raise ValueError(f"waving pair (video {pair.video}, t={pair.t}): exact tracks need the simulator's field "
                         "(a video with clean depth)")
    tr, gt = pair.tracks, pair.truth
    h, w = gt.valid.shape
    u = np.clip(np.rint(tr.points0[:, 0]).astype(np.int64), 0, w - 1)
    v = np.clip(np.rint(tr.points0[:, 1]).astype(np.int64), 0, h - 1)
    ok = tr.valid & gt.valid[v, u] & (gt.field[0, v, u] > 0)
    u, v = u[ok], v[ok]
    P0 = unproject(tr.points0[ok].astype(np.float64), gt.field[0, v, u].astype(np.float64), K)
    points1 = tr.points1.copy()
    points1[ok] = project(P0 + gt.field[1:, v, u].T.astype(np.float64), K)
    return dataclasses.replace(tr, points1=points1, valid=ok)


def frame_pose(video: Video, frame: str, obj: str, t: int) -> np.ndarray:
    """``T_cf`` (4,4): pose in the camera frame of the frame errors are expressed in at time t."""
    name = frame if frame in video.poses else obj
    return np.asarray(video.poses[name][t], np.float64)


def fit_points(P0: np.ndarray, P1: np.ndarray, fc: FitConfig, seed: int) -> np.ndarray | None:
    """Rigid motion (4,4) mapping ``P0`` (N,3) to ``P1`` by RANSAC + Kabsch; None if too few points."""
    return ransac_kabsch_or_none(P0, P1, min_points=fc.min_points, iters=fc.iters, threshold=fc.threshold_m, rng=seed)


def fit_motion(label: MotionFieldLabel, K: np.ndarray, fc: FitConfig, seed: int) -> np.ndarray | None:
    """Rigid motion (4,4, camera frame, maps points at t to t2) fitted to a motion field; None if too few points."""
    vs, us = np.nonzero(label.valid & (label.field[0] > 0))
    uv = np.stack([us, vs], 1).astype(np.float64)
    P0 = unproject(uv, label.field[0, vs, us].astype(np.float64), K)
    return fit_points(P0, P0 + label.field[1:, vs, us].T.astype(np.float64), fc, seed)


def pair_errors(T_fit: np.ndarray | None, T_gt: np.ndarray, T_cf: np.ndarray) -> tuple[float, float]:
    """(translation squared error mm^2, rotation ||R - R_gt||_F) in frame f; a failed fit counts as identity."""
    T = np.eye(4) if T_fit is None else T_fit
    to_f = invert(T_cf)
    A, B = conjugate(to_f, T), conjugate(to_f, T_gt)
    dt = (A[:3, 3] - B[:3, 3]) * 1000.0
    return float(dt @ dt), float(rotation_error_fro(A, B))


def field_errors(lab: MotionFieldLabel, gt: MotionFieldLabel) -> dict[str, float]:
    """Per-pixel errors of a label against the simulator's field on the pixels both define: motion EPE (mean,
    median) and depth error (mean), in mm (NaN when no pixel is shared)."""
    both = lab.valid & gt.valid
    if not both.any():
        return {"field_epe_mm": float("nan"), "field_epe_median_mm": float("nan"), "depth_err_mm": float("nan")}
    e = np.linalg.norm(lab.field[1:, both] - gt.field[1:, both], axis=0) * 1000.0
    dz = np.abs(lab.field[0, both] - gt.field[0, both]) * 1000.0
    return {"field_epe_mm": float(e.mean()), "field_epe_median_mm": float(np.median(e)),
            "depth_err_mm": float(dz.mean())}


def noisy_video(video: Video, std_m: float, rng: np.random.Generator) -> Video:
    """The video with Gaussian noise of ``std_m`` added to every measured depth pixel (holes stay holes)."""
    if std_m <= 0:
        return video
    d = video.depth.astype(np.float32)
    noisy = d + rng.normal(0.0, std_m, d.shape).astype(np.float32)
    noisy = np.where((d > 0) & (noisy > 0), noisy, 0.0).astype(np.float32)
    return dataclasses.replace(video, depth=noisy)


def waving_records(labeler: Labeler, waving: list[WavingVideo], wc: WavingEvalConfig, fc: FitConfig, seed: int,
                   std_m: float = 0.0, max_frames: int = 0, keep_labels: int = -1, extra_frames: Sequence[str] = ()
                   ) -> tuple[list[dict[str, Any]], dict[int, list[MotionFieldLabel]]]:
    """Per-pair SE(3) errors of one labeler on the waving set (optionally with added depth noise).

    Returns the records (video, object, t, trans_sq_mm2 in ``wc.frame``, ``trans_sq_mm2@<f>`` for each of
    ``extra_frames``, rot_fro (the same in every frame), fit_ok, points, the true rotation's speed ``deg_per_s``
    and both rotation vectors ``rotvec_fit`` / ``rotvec_gt`` (rad, camera frame)) and, for video index
    ``keep_labels``, the labels themselves (for pictures).
    """
    records, kept = [], {}
    for wv in waving:
        pairs = wv.pairs[:max_frames] if max_frames else wv.pairs
        if not pairs:
            continue
        v = noisy_video(wv.video, std_m, np.random.default_rng([seed, 7, pairs[0].video, int(round(std_m * 1e6))]))
        labels = label_pairs(labeler, v, [(p.t, p.t2, p.mask, p.tracks) for p in pairs], wc.object)
        if pairs[0].video == keep_labels:
            kept[keep_labels] = labels
        for p, lab in zip(pairs, labels):
            rec = pair_record(v, wv.object_name, p, fit_motion(lab, v.K, fc, seed), int(np.count_nonzero(lab.valid)),
                              wc, extra_frames)
            if p.truth is not None:
                rec.update(field_errors(lab, p.truth))
            records.append(rec)
    return records, kept


def pair_record(v: Video, object_name: str, p: WavingPair, T_fit: np.ndarray | None, points: int,
                wc: WavingEvalConfig, extra_frames: Sequence[str] = ()) -> dict[str, Any]:
    """One frame pair's record (see :func:`waving_records`) of a fitted motion."""
    T_gt = gt_object_motion(v, wc.object, p.t, p.t2)
    tse, rot = pair_errors(T_fit, T_gt, frame_pose(v, wc.frame, wc.object, p.t))
    w_gt = so3_log(T_gt[:3, :3])
    rec = {"video": v.name, "object": object_name, "t": p.t, "trans_sq_mm2": tse, "rot_fro": rot,
           "fit_ok": T_fit is not None, "points": points,
           "deg_per_s": float(np.degrees(np.linalg.norm(w_gt)) * v.fps / (p.t2 - p.t)),
           "rotvec_gt": w_gt.tolist(),
           "rotvec_fit": (np.zeros(3) if T_fit is None else so3_log(T_fit[:3, :3])).tolist()}
    for f in extra_frames:
        rec[f"trans_sq_mm2@{f}"] = pair_errors(T_fit, T_gt, frame_pose(v, f, wc.object, p.t))[0]
    return rec


def depth_lookup_split(waving: list[WavingVideo], wc: WavingEvalConfig, fc: FitConfig, seed: int,
                       direct: DirectConfig) -> dict[str, list[dict[str, Any]]]:
    """The direct method with the tracker's error in only one of its two effects, per pair records:

    - ``tracker_pixels_exact_depth``: the tracker's end pixels, frame t2's depth read at the exact ends;
    - ``exact_pixels_tracker_depth``: the exact end pixels, the depth read where the tracker ended.

    With a window tracker the second carries most of the rotation bias: a track pulled short reads the frame-t2
    surface at the wrong point (needs ``pair.truth``; the tracker's own track set, as :func:`exact_tracks`). The
    fit is on the tracks themselves (no per-pixel averaging); with dense tracks (one per pixel, from its centre)
    that is the direct labeler's field, and the same fit with both ends exact / both from the tracker gives the
    decomposition's direct rows (measured: 0.254 / 0.746 mm^2 on the tiny waving set)."""
    out: dict[str, list[dict[str, Any]]] = {"tracker_pixels_exact_depth": [], "exact_pixels_tracker_depth": []}
    for wv in waving:
        v = wv.video
        for p in wv.pairs:
            ex = exact_tracks(p, v.K)
            for name, xy, at in (("tracker_pixels_exact_depth", p.tracks.points1, ex.points1),
                                 ("exact_pixels_tracker_depth", ex.points1, p.tracks.points1)):
                td, P0, P1 = lift_tracks(p.tracks.points0, xy, ex.valid, v.depth[p.t], v.depth[p.t2], v.K,
                                         direct.max_abs_dz, depth_points1=at, lookup=direct.depth_lookup,
                                         edge_tol_m=direct.depth_edge_tol_m)
                keep = td.keep & p.mask[td.v0, td.u0]
                out[name].append(pair_record(v, wv.object_name, p, fit_points(P0[keep], P1[keep], fc, seed),
                                             int(keep.sum()), wc))
    return out


def lookup_floor(waving: list[WavingVideo], wc: WavingEvalConfig, fc: FitConfig, seed: int, max_abs_dz: float,
                 edge_tol_m: float) -> dict[str, list[dict[str, Any]]]:
    """The direct method's own floor per depth lookup (``nearest`` / ``bilinear``, ``label.lifting``): exact
    tracks (:func:`exact_tracks`) lifted on the simulator's clean depth, so the only error left is reading the
    depth at a sub-pixel end (per pair records; needs ``pair.truth`` and clean depth). Measured on the tiny waving
    set: nearest 0.146 mm^2, bilinear 0.010: half a pixel on a sloped surface is a structured error."""
    out: dict[str, list[dict[str, Any]]] = {"nearest": [], "bilinear": []}
    for wv in waving:
        v = wv.video
        if v.depth_clean is None:
            raise ValueError(f"waving video {v.name!r}: the depth-lookup floor needs the simulator's clean depth")
        for p in wv.pairs:
            ex = exact_tracks(p, v.K)
            for lookup, recs in out.items():
                td, P0, P1 = lift_tracks(ex.points0, ex.points1, ex.valid, v.depth_clean[p.t], v.depth_clean[p.t2],
                                         v.K, max_abs_dz, lookup=lookup, edge_tol_m=edge_tol_m)
                keep = td.keep & p.mask[td.v0, td.u0]
                recs.append(pair_record(v, wv.object_name, p, fit_points(P0[keep], P1[keep], fc, seed),
                                        int(keep.sum()), wc))
    return out


def summarize(records: list[dict[str, Any]], fast_deg_per_s: float | None = None,
              trim_fraction: float = 0.01) -> dict[str, Any]:
    """Mean / median translation MSE (mm^2) and rotation error over pairs, overall and per object; the rotation
    gain when the records carry rotation vectors, and ``by_speed`` (:func:`by_speed`) given ``fast_deg_per_s``.
    ``translation_mse_trimmed``: the mean without the worst ``trim_fraction`` of the pairs."""
    def stats(rs: list[dict[str, Any]]) -> dict[str, float]:
        t = np.array([r["trans_sq_mm2"] for r in rs])
        r_ = np.array([r["rot_fro"] for r in rs])
        kept = np.sort(t)[:max(1, len(t) - int(trim_fraction * len(t)))]
        out = {"translation_mse": float(t.mean()), "translation_mse_median": float(np.median(t)),
               "translation_mse_trimmed": float(kept.mean()),
               "translation_rmse_mm": float(np.sqrt(t.mean())), "rotation_fro": float(r_.mean()),
               "rotation_fro_median": float(np.median(r_)), "pairs": float(len(rs)),
               "fit_failures": float(sum(not x["fit_ok"] for x in rs)),
               "mean_points": float(np.mean([x["points"] for x in rs]))}
        for k in ("field_epe_mm", "field_epe_median_mm", "depth_err_mm"):
            vals = [x[k] for x in rs if k in x and np.isfinite(x[k])]
            if vals:
                out[k] = float(np.mean(vals)) if k != "field_epe_median_mm" else float(np.median(vals))
        return out

    if not records:
        raise ValueError("waving evaluation: no frame pair was evaluated (empty videos or masks too small)")
    out: dict[str, Any] = stats(records)
    if all("rotvec_gt" in r for r in records):
        out["rotation_gain"] = rotation_gain(records)
    if fast_deg_per_s is not None:
        out["by_speed"] = by_speed(records, fast_deg_per_s)
    objs = sorted({r["object"] for r in records})
    out["per_object"] = {o: stats([r for r in records if r["object"] == o]) for o in objs}
    return out


def rotation_gain(records: list[dict[str, Any]]) -> float:
    """Least-squares gain of the fitted on the true rotation vectors, ``sum w_fit . w_gt / sum |w_gt|^2`` (1 =
    unbiased, < 1 = the rotation is under-estimated); NaN without rotation."""
    wf = np.array([r["rotvec_fit"] for r in records], np.float64).reshape(-1, 3)
    wg = np.array([r["rotvec_gt"] for r in records], np.float64).reshape(-1, 3)
    den = float((wg * wg).sum())
    return float((wf * wg).sum() / den) if den > 0 else float("nan")


def by_speed(records: list[dict[str, Any]], fast_deg_per_s: float) -> dict[str, dict[str, float]]:
    """Translation MSE, rotation error and rotation gain of the slow and the fast pairs (true rotation below /
    above ``fast_deg_per_s``)."""
    out = {}
    for name, sel in (("slow", [r for r in records if r["deg_per_s"] <= fast_deg_per_s]),
                      ("fast", [r for r in records if r["deg_per_s"] > fast_deg_per_s])):
        out[name] = {"pairs": float(len(sel)),
                     "translation_mse": float(np.mean([r["trans_sq_mm2"] for r in sel])) if sel else float("nan"),
                     "rotation_fro": float(np.mean([r["rot_fro"] for r in sel])) if sel else float("nan"),
                     "rotation_gain": rotation_gain(sel) if sel else float("nan")}
    return out


def common_pairs(records: dict[str, list[dict[str, Any]]], trim_fraction: float) -> dict[str, Any]:
    """Both methods on the pairs where every method's fit succeeded (failures excluded instead of counted as
    "no motion"), with the reductions on that set. The methods' records must be on the same pairs, in order
    (checked: the stage's paired statistics rely on it)."""
    keys = {m: [(r["video"], r["t"]) for r in rs] for m, rs in records.items()}
    if any(k != keys["direct"] for k in keys.values()):
        raise AssertionError("eval_estimator: the methods' waving records are not on the same pairs")
    ok = [all(rs[i]["fit_ok"] for rs in records.values()) for i in range(len(records["direct"]))]
    out: dict[str, Any] = {}
    for m, rs in records.items():
        s_ = summarize([r for r, o in zip(rs, ok) if o], trim_fraction=trim_fraction)
        out[m] = {k: v for k, v in s_.items() if k != "per_object"}
    out["translation_mse_reduction"] = reduction(out["estimator"]["translation_mse"], out["direct"]["translation_mse"])
    out["rotation_fro_reduction"] = reduction(out["estimator"]["rotation_fro"], out["direct"]["rotation_fro"])
    return out


def in_frame(records: list[dict[str, Any]], frame: str) -> list[dict[str, Any]]:
    """The records with their translation error in ``frame`` (kept by ``waving_records(extra_frames=...)``)."""
    return [{**r, "trans_sq_mm2": r[f"trans_sq_mm2@{frame}"]} for r in records]


def error_decomposition(labelers: dict[str, Labeler], waving: list[WavingVideo], wc: WavingEvalConfig,
                        fc: FitConfig, seed: int, tracked: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """Where the SE(3) errors come from: both methods with the simulator's exact tracks (:func:`exact_tracks`),
    in the object's own frame, and both together; headline figures and the reduction of each; the direct
    method with the tracker's error in its pixels only or in its depth lookup only (:func:`depth_lookup_split`);
    the estimator's motion base alone (``estimator_base_only``: the network's residual switched off, LK and exact
    tracks; what the network adds over its classical base); the depth lookup itself (``depth_lookup``): the
    direct method with the other lookup on the same tracks (the estimator labeler reads dz bilinear, the direct
    one nearest: how much of the gap is the lookup, not the model) and each lookup's floor (:func:`lookup_floor`);
    and the like-for-like comparison (``same_lookup``): the direct method reading depth as the estimator labeler
    does (its lookup, ``max_abs_dz`` and edge tolerance), with the tracker's and the exact tracks, and the
    estimator's reduction against it.

    ``tracked``: each method's records with the tracker's tracks, with the object-frame error
    (``extra_frames=(wc.object,)``); only the exact-tracks pass labels the waving set again. ``labelers["direct"]``
    is a :class:`DirectLabeler` (its ``max_abs_dz`` filters the depth-lookup split)."""
    exact = [dataclasses.replace(wv, pairs=[dataclasses.replace(p, tracks=exact_tracks(p, wv.video.K))
                                            for p in wv.pairs]) for wv in waving]
    exact_rec = {m: waving_records(labelers[m], exact, wc, fc, seed, extra_frames=(wc.object,))[0] for m in METHODS}
    keys = ("translation_mse", "translation_mse_median", "rotation_fro", "rotation_gain", "field_epe_mm", "by_speed")
    out: dict[str, Any] = {}
    for name, recs in (("exact_tracks", exact_rec),
                       ("object_frame", {m: in_frame(tracked[m], wc.object) for m in METHODS}),
                       ("exact_tracks_object_frame", {m: in_frame(exact_rec[m], wc.object) for m in METHODS})):
        row: dict[str, Any] = {}
        for m in METHODS:
            s_ = summarize(recs[m], wc.fast_deg_per_s)
            row[m] = {k: s_[k] for k in keys if k in s_}
        row["translation_mse_reduction"] = reduction(row["estimator"]["translation_mse"],
                                                     row["direct"]["translation_mse"])
        row["rotation_fro_reduction"] = reduction(row["estimator"]["rotation_fro"], row["direct"]["rotation_fro"])
        out[name] = row
    def row(recs: list[dict[str, Any]]) -> dict[str, Any]:
        s_ = summarize(recs, wc.fast_deg_per_s)
        return {k: s_[k] for k in keys if k in s_}

    model = labelers["estimator"].model
    model.residual_gain = 0.0
    try:
        out["estimator_base_only"] = {name: row(waving_records(labelers["estimator"], w, wc, fc, seed)[0])
                                      for name, w in (("tracker", waving), ("exact_tracks", exact))}
    finally:
        model.residual_gain = 1.0
    dcfg = labelers["direct"].cfg
    out["direct_depth_lookup"] = {name: row(recs) for name, recs in
                                  depth_lookup_split(waving, wc, fc, seed, dcfg).items()}
    other = "bilinear" if dcfg.depth_lookup == "nearest" else "nearest"
    swapped = DirectLabeler(dataclasses.replace(dcfg, depth_lookup=other))
    swapped_rec = waving_records(swapped, waving, wc, fc, seed)[0]
    out["depth_lookup"] = {
        f"direct_{other}": row(swapped_rec),
        "exact_tracks_clean_depth": {name: row(recs) for name, recs in
                                     lookup_floor(waving, wc, fc, seed, dcfg.max_abs_dz,
                                                  dcfg.depth_edge_tol_m).items()}}
    # like for like: the direct method reading depth as the estimator labeler does, on both track sets
    ecfg = labelers["estimator"].cfg
    same = dataclasses.replace(dcfg, depth_lookup=ecfg.depth_lookup, max_abs_dz=ecfg.max_abs_dz,
                               depth_edge_tol_m=ecfg.depth_edge_tol_m)
    if same == dcfg:
        same_rec = {"tracker": tracked["direct"], "exact_tracks": exact_rec["direct"]}
    else:
        like = DirectLabeler(same)
        same_rec = {"tracker": swapped_rec if same == swapped.cfg else waving_records(like, waving, wc, fc, seed)[0],
                    "exact_tracks": waving_records(like, exact, wc, fc, seed)[0]}
    est_mse = {"tracker": row(tracked["estimator"])["translation_mse"],
               "exact_tracks": out["exact_tracks"]["estimator"]["translation_mse"]}
    out["same_lookup"] = {}
    for name, recs in same_rec.items():
        r = row(recs)
        out["same_lookup"][name] = {"direct": r, "translation_mse_reduction": reduction(est_mse[name],
                                                                                        r["translation_mse"])}
    # the alignment's share: the estimator without it, and the direct method with it (like for like)
    unaligned = EstimatorLabeler(dataclasses.replace(ecfg, align="none", resolution=labelers["estimator"].size),
                                 model=model)
    ad = row(aligned_direct_records(waving, wc, fc, seed, labelers["direct"], ecfg))
    out["alignment"] = {
        "estimator_unaligned": row(waving_records(unaligned, waving, wc, fc, seed)[0]),
        "direct_aligned": ad,
        "translation_mse_reduction_vs_direct_aligned": reduction(est_mse["tracker"], ad["translation_mse"])}
    return out


def aligned_direct_records(waving: list[WavingVideo], wc: WavingEvalConfig, fc: FitConfig, seed: int,
                           direct: DirectLabeler, ecfg: EstimatorLabelerConfig) -> list[dict[str, Any]]:
    """The direct method with the estimator labeler's alignment (``geometry.align.align_to_depth``, its settings):
    the direct field's RANSAC + Kabsch fit refined against frame t2's raw depth at every mask pixel with a depth
    and against the direct method's kept tracks. The classical half of the estimator labeler's pipeline, for a
    like-for-like reference (per pair records)."""
    out = []
    for wv in waving:
        v = wv.video
        labels = label_pairs(direct, v, [(p.t, p.t2, p.mask, p.tracks) for p in wv.pairs], wc.object)
        for p, lab in zip(wv.pairs, labels):
            T = fit_motion(lab, v.K, fc, seed)
            tr = p.tracks
            td, P0, _ = lift_tracks(tr.points0, tr.points1, tr.valid, v.depth[p.t], v.depth[p.t2], v.K,
                                    direct.cfg.max_abs_dz, lookup=direct.cfg.depth_lookup,
                                    edge_tol_m=direct.cfg.depth_edge_tol_m)
            keep = td.keep & p.mask[td.v0, td.u0]
            vs, us = np.nonzero(p.mask & (v.depth[p.t] > 0))
            if T is not None:
                X = unproject(np.stack([us, vs], 1).astype(np.float64), v.depth[p.t][vs, us].astype(np.float64), v.K)
                T = align_to_depth(X, v.depth[p.t2], v.K, T, P0[keep], np.asarray(tr.points1, np.float64)[keep],
                                   **ecfg.align_options())
            out.append(pair_record(v, wv.object_name, p, T, int(keep.sum()), wc))
    return out


def reduction(est: float, direct: float) -> float:
    """``1 - est / direct`` (the fraction of the direct method's error the estimator removes)."""
    return float(1.0 - est / direct) if direct > 0 else float("nan")


# ----------------------------------------------------------------------------------------------- stage
def _estimator_labeler(ec: EvalEstimatorConfig, ckpt: Path) -> EstimatorLabeler:
    return EstimatorLabeler(dataclasses.replace(ec.estimator, checkpoint=str(ckpt)))


def _flat(d: dict[str, Any], prefix: str = "") -> dict[str, float]:
    out: dict[str, float] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flat(v, key + "."))
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out[key] = float(v)
    return out


def run(cfg: Any, ctx: Any) -> dict[str, float]:
    """Stage entry (``cfg``: the typed root Config; ``ctx``: ``motionfield.stage.StageContext``)."""
    from motionfield.evaluation import estimator_plots as plots
    from motionfield.io import atomic_path, save_json

    ec: EvalEstimatorConfig = cfg.eval_estimator
    seed = int(cfg.run.seed)
    t0 = time.perf_counter()
    ckpt = ctx.inp(ec.checkpoint)
    labelers: dict[str, Labeler] = {"direct": DirectLabeler(ec.direct), "estimator": _estimator_labeler(ec, ckpt)}
    result: dict[str, Any] = {"checkpoint": str(ec.checkpoint)}
    test = None
    if ec.synthetic.enabled:
        test = _synthetic_source(ctx.inp(ec.simgen_dir), ec)
        result["synthetic"] = synthetic_eval(labelers["estimator"].model, test, seed, ec.synthetic.batch_size,
                                             ec.direct.max_abs_dz, ctx.progress)
    waving, kept, records = None, {}, {}
    if ec.waving.enabled:
        waving = load_waving(ctx.inp(ec.waving_dir), ec.waving, build_tracker(ec.waving.tracker), seed, ctx.progress)
        fig_video = min(ec.figures.video, len(waving) - 1)
        decompose = ec.waving.decomposition
        if decompose and any(p.truth is None for wv in waving for p in wv.pairs):
            raise ValueError(f"{ec.waving_dir}: eval_estimator.waving.decomposition needs the simulator's field "
                             "(videos with clean depth); set it to false for videos without")
        result["waving"] = {}
        for name, lab in labelers.items():
            records[name], k = waving_records(lab, waving, ec.waving, ec.fit, seed, keep_labels=fig_video,
                                              extra_frames=(ec.waving.object,) if decompose else ())
            kept[name] = k.get(fig_video, [])
            result["waving"][name] = summarize(records[name], ec.waving.fast_deg_per_s, ec.waving.trim_fraction)
        w = result["waving"]
        w["common"] = common_pairs(records, ec.waving.trim_fraction)  # checks the records are paired
        w["translation_mse_reduction"] = reduction(w["estimator"]["translation_mse"], w["direct"]["translation_mse"])
        lo, hi = reduction_interval([r["trans_sq_mm2"] for r in records["estimator"]],
                                    [r["trans_sq_mm2"] for r in records["direct"]],
                                    [r["video"] for r in records["direct"]], ec.waving.bootstrap, seed)
        w["translation_mse_reduction_ci95"] = {"lo": lo, "hi": hi}
        w["translation_mse_trimmed_reduction"] = reduction(w["estimator"]["translation_mse_trimmed"],
                                                           w["direct"]["translation_mse_trimmed"])
        w["trim_fraction"] = float(ec.waving.trim_fraction)
        w["translation_mse_median_reduction"] = reduction(w["estimator"]["translation_mse_median"],
                                                          w["direct"]["translation_mse_median"])
        w["rotation_fro_reduction"] = reduction(w["estimator"]["rotation_fro"], w["direct"]["rotation_fro"])
        if decompose:
            w["decomposition"] = error_decomposition(labelers, waving, ec.waving, ec.fit, seed, records)
        result["robustness"] = robustness_curve(labelers, waving, ec, seed, result["waving"], ctx.progress)
    result["ablation"] = ablation(ec, ctx, seed, test, waving)
    result["wall_s"] = time.perf_counter() - t0
    pic, frames = None, None
    if waving and kept.get("estimator"):
        pic, frames = plots.side_by_side(waving[min(ec.figures.video, len(waving) - 1)], kept, ec)
    out_plots = ctx.out(ec.plots_dir)
    with atomic_path(out_plots, is_dir=True) as tmp:
        figs = plots.write_all(tmp, result, records, pic)
    save_json(ctx.out(ec.metrics_file), result)
    for name, fig in figs.items():
        ctx.log_figure(fig, f"eval_estimator/{name}.png")
    if pic is not None:
        ctx.log_image(pic, "eval_estimator/side_by_side.png")
        ctx.log_video(frames, "eval_estimator/direct_vs_estimator.mp4", fps=waving[0].video.fps)
    ctx.log_artifact(ctx.out(ec.metrics_file), "eval_estimator")
    ctx.log_artifact(out_plots, "eval_estimator/plots")
    return _flat({k: v for k, v in result.items() if k in ("synthetic", "waving", "ablation", "wall_s")})


def _synthetic_source(root: Path, ec: EvalEstimatorConfig) -> Sequence[dict]:
    from motionfield.simgen.shards import open_split

    split = open_split(root, ec.synthetic.split, cache_shards=2)
    n = len(split) if not ec.synthetic.max_samples else min(len(split), ec.synthetic.max_samples)
    return [split[i] for i in range(n)]


def robustness_curve(labelers: dict[str, Labeler], waving: list[WavingVideo], ec: EvalEstimatorConfig, seed: int,
                     clean: dict[str, Any], progress: Callable) -> dict[str, Any]:
    """Translation MSE / rotation error of both methods against the std of injected depth noise."""
    rc = ec.robustness
    curve: dict[str, Any] = {"std_mm": list(map(float, rc.std_mm))}
    for name in METHODS:
        curve[name] = {"translation_mse": [], "rotation_fro": []}
    for std in progress(rc.std_mm, desc="robustness", total=len(rc.std_mm)):
        for name in METHODS:
            if std == 0 and not rc.max_frames:
                s = clean[name]
            else:
                s = summarize(waving_records(labelers[name], waving, ec.waving, ec.fit, seed, std_m=std / 1000.0,
                                             max_frames=rc.max_frames)[0])
            curve[name]["translation_mse"].append(s["translation_mse"])
            curve[name]["rotation_fro"].append(s["rotation_fro"])
    return curve


def ablation(ec: EvalEstimatorConfig, ctx: Any, seed: int, test: Sequence[dict] | None,
             waving: list[WavingVideo] | None) -> dict[str, Any]:
    """Synthetic and waving errors of each intrinsics-map variant's estimator."""
    out: dict[str, Any] = {}
    for variant in ec.ablation.variants:
        ckpt = ctx.inp(Path(ec.ablation.models_dir) / variant / ec.ablation.checkpoint)
        if not ckpt.is_file():
            raise FileNotFoundError(f"{ckpt}: no estimator for intrinsics-map variant {variant!r} (run `dvc repro "
                                    f"train_estimator_ablation`, or set eval_estimator.ablation.variants=[])")
        lab = _estimator_labeler(ec, ckpt)
        row: dict[str, Any] = {}
        if test is not None:
            syn = synthetic_eval(lab.model, test, seed, ec.synthetic.batch_size, ec.direct.max_abs_dz)["estimator"]
            row.update(synthetic_motion_epe_mm=syn["motion_epe_mm_mean"], synthetic_depth_mae_mm=syn["depth_mm_mean"])
        if waving is not None:
            s = summarize(waving_records(lab, waving, ec.waving, ec.fit, seed)[0])
            row.update(waving_translation_mse=s["translation_mse"], waving_rotation_fro=s["rotation_fro"])
        out[variant] = row
    return out
