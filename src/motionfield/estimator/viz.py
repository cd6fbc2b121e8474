"""Pictures of the estimator: the noise model per transform, and input / prediction / ground truth.

``python -m motionfield.estimator.viz --data data/simgen --out docs/img/estimator_augment.png`` draws the
per-transform picture of the README from a simgen sample.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from motionfield.estimator.augment import Augmenter  # noqa: E402
from motionfield.estimator.config import TRANSFORM_FIELDS, AugmentConfig  # noqa: E402


def _show(ax, img, title: str, cmap: str, vmin: float | None = None, vmax: float | None = None,
          mask: np.ndarray | None = None):
    """Draw ``img`` where ``mask`` (grey elsewhere) with fixed colour limits."""
    img = np.where(mask, img, np.nan) if mask is not None else img
    ax.set_facecolor("0.82")  # off-mask pixels (NaN) show the grey background
    im = ax.imshow(img, cmap=cmap, vmin=vmin, vmax=vmax, interpolation="nearest")
    if title:
        ax.set_title(title, fontsize=7)
    ax.set_xticks([])
    ax.set_yticks([])
    return im


def _overlay(ax, obj: np.ndarray, valid: np.ndarray) -> None:
    """Object pixels without a value in black (holes / invalid tracks)."""
    rgba = np.zeros(obj.shape + (4,))
    rgba[obj & ~valid, 3] = 1.0
    ax.imshow(rgba, interpolation="nearest")


AUG_COLUMNS = ("depth - median (mm)", "depth change (mm)", "flow-z dz (mm)", "dz change (mm)",
               "track error (px)")


def _aug_row(ax_row, obs: dict, clean: dict, ref: float, dz_lim: float) -> None:
    """One observation: depth, its change vs clean, dz, its change, pixel-track error; holes / invalid black."""
    obj, m, d, v = clean["mask"], obs["mask"], obs["depth"], obs["valid"]
    has_d = m & (d > 0)
    _show(ax_row[0], (d - ref) * 1000, "", "viridis", -40, 40, has_d)
    _overlay(ax_row[0], obj, has_d)
    _show(ax_row[1], (d - clean["depth"]) * 1000, "", "coolwarm", -3, 3, has_d)
    _overlay(ax_row[1], obj, has_d)
    _show(ax_row[2], obs["flow"][2] * 1000, "", "coolwarm", -dz_lim, dz_lim, v)
    _overlay(ax_row[2], obj, v)
    _show(ax_row[3], (obs["flow"][2] - clean["flow"][2]) * 1000, "", "coolwarm", -3, 3, v)
    _overlay(ax_row[3], obj, v)
    err = np.linalg.norm(obs["flow"][:2] - clean["flow"][:2], axis=0)
    _show(ax_row[4], err, "", "YlOrRd", 0, 1.5, v)
    _overlay(ax_row[4], obj, v)


def augmentation_figure(sample: dict, cfg: AugmentConfig, seed: int = 0,
                        names: Sequence[str] | None = None):
    """One row per transform (applied alone, forced) between the clean observation and the full random mix.

    Columns: input depth, its change from the clean depth, flow-z (dz), its change, pixel-track error; pixels of
    the object without a value (depth hole, invalid track, outside a subset mask) are black.
    """
    aug = Augmenter(cfg)
    names = list(names or TRANSFORM_FIELDS)
    clean = aug.state(sample).observation()
    m = clean["mask"]
    ref = float(np.median(clean["depth"][m])) if m.any() else 0.5
    dzv = np.abs(clean["flow"][2][clean["valid"]])
    dz_lim = max(2.0, float(np.percentile(dzv, 99)) * 1000 * 1.5) if dzv.size else 5.0
    rows = [("clean", clean)]
    for k, name in enumerate(names):
        rows.append((name, aug.apply_only(sample, name, np.random.default_rng([seed, k])).observation()))
    rows.append(("all, random order", aug(sample, np.random.default_rng([seed, 999])).observation()))
    fig, axes = plt.subplots(len(rows), len(AUG_COLUMNS), figsize=(7.0, 1.3 * len(rows)), squeeze=False)
    for r, (ax_row, (label, obs)) in enumerate(zip(axes, rows)):
        _aug_row(ax_row, obs, clean, ref, dz_lim)
        ax_row[0].set_ylabel(label, fontsize=7)
        if r == 0:
            for ax, title in zip(ax_row, AUG_COLUMNS):
                ax.set_title(title, fontsize=7)
    fig.tight_layout(pad=0.3, h_pad=0.3, w_pad=0.2)
    return fig


def prediction_figure(model, dataset, n: int = 4):
    """Rows = ``n`` samples spread over ``dataset`` (an EstimatorDataset): input depth, input dz, predicted and
    true depth, predicted and true |motion|, motion error (mm)."""
    idx = np.unique(np.linspace(0, len(dataset) - 1, min(n, len(dataset))).round().astype(int))
    items = [dataset[int(i)] for i in idx]
    stack = {k: np.stack([it[k] for it in items]) for k in ("depth", "flow", "mask", "valid", "K")}
    pd, pm = model.predict_batch(stack["depth"], stack["flow"], stack["mask"], stack["K"], stack["valid"])
    fig, axes = plt.subplots(len(items), 7, figsize=(11, 1.7 * len(items)), squeeze=False)
    for r, it in enumerate(items):
        m, v = it["mask"], it["valid"]
        ref = float(np.median(it["gt_depth"][m])) if m.any() else 0.5
        gm = np.linalg.norm(it["gt_motion"], axis=0) * 1000
        vmax = max(1.0, float(gm[m].max())) if m.any() else 1.0
        d_in = np.where(it["depth"] > 0, (it["depth"] - ref) * 1000, np.nan)
        _show(axes[r, 0], d_in, "input depth-med (mm)", "viridis", -40, 40, m)
        _show(axes[r, 1], it["flow"][2] * 1000, "input dz (mm)", "coolwarm", -vmax, vmax, v)
        _show(axes[r, 2], (pd[r] - ref) * 1000, "pred depth", "viridis", -40, 40, m)
        _show(axes[r, 3], (it["gt_depth"] - ref) * 1000, "GT depth", "viridis", -40, 40, m)
        _show(axes[r, 4], np.linalg.norm(pm[r], axis=0) * 1000, "pred |motion| (mm)", "magma", 0, vmax, m)
        _show(axes[r, 5], gm, "GT |motion| (mm)", "magma", 0, vmax, m)
        err = np.linalg.norm(pm[r] - it["gt_motion"], axis=0) * 1000
        epe = float(err[m].mean()) if m.any() else float("nan")
        _show(axes[r, 6], err, f"error (mean {epe:.2f} mm)", "viridis", 0, max(1.0, vmax / 2), m)
    fig.tight_layout(pad=0.3)
    return fig


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Draw the per-transform augmentation picture of a simgen sample.")
    ap.add_argument("--data", default="data/simgen", help="simgen output folder")
    ap.add_argument("--split", default="val")
    ap.add_argument("--index", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="docs/img/estimator_augment.png")
    a = ap.parse_args(argv)
    from motionfield.config import load
    from motionfield.simgen.shards import open_split

    cfg = load().estimator.augment
    fig = augmentation_figure(open_split(a.data, a.split)[a.index], cfg, a.seed)
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.out, dpi=90)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
