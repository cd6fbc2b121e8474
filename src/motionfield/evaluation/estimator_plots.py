"""Tables and figures of ``eval_estimator``: CSVs for DVC plots, matplotlib figures, direct-vs-estimator pictures."""
from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from motionfield.label.labelers import OracleLabeler  # noqa: E402
from motionfield.label.overlay import motion_scale, overlay_field  # noqa: E402
from motionfield.media import image_grid  # noqa: E402

COLORS = {"direct": "#d95f02", "estimator": "#1b9e77"}


def _write_csv(path: Path, header: list[str], rows: list[list[Any]]) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)


def bar_figure(waving: dict[str, Any]):
    """Translation MSE and rotation error (mean and median), direct vs estimator."""
    fig, axes = plt.subplots(1, 2, figsize=(7.5, 3.0))
    for ax, (key, label) in zip(axes, (("translation_mse", "translation MSE (mm$^2$)"),
                                       ("rotation_fro", r"rotation $\|R-R_{gt}\|_F$"))):
        x = np.arange(2)
        for j, m in enumerate(("direct", "estimator")):
            vals = [waving[m][key], waving[m][f"{key}_median"]]
            ax.bar(x + (j - 0.5) * 0.38, vals, 0.38, label=m, color=COLORS[m])
        ax.set_xticks(x, ["mean", "median"])
        ax.set_ylabel(label)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend()
    red = waving.get("translation_mse_reduction", float("nan"))
    fig.suptitle(f"waving set, gripper frame: translation MSE -{100 * red:.0f}% vs direct", fontsize=10)
    fig.tight_layout()
    return fig


def robustness_figure(curve: dict[str, Any]):
    std = curve["std_mm"]
    fig, axes = plt.subplots(1, 2, figsize=(7.5, 3.0))
    for ax, (key, label) in zip(axes, (("translation_mse", "translation MSE (mm$^2$)"),
                                       ("rotation_fro", r"rotation $\|R-R_{gt}\|_F$"))):
        for m in ("direct", "estimator"):
            ax.plot(std, curve[m][key], "o-", label=m, color=COLORS[m])
        ax.set_xlabel("injected depth noise std (mm)")
        ax.set_ylabel(label)
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.suptitle("adversarial robustness (waving set)", fontsize=10)
    fig.tight_layout()
    return fig


ABLATION_COLUMNS = ("synthetic_motion_epe_mm", "synthetic_depth_mae_mm", "waving_translation_mse",
                    "waving_rotation_fro")


def ablation_rows(ablation: dict[str, Any]) -> list[list[Any]]:
    return [[v, *[ablation[v].get(c, float("nan")) for c in ABLATION_COLUMNS]] for v in ablation]


def ablation_figure(ablation: dict[str, Any]):
    rows = ablation_rows(ablation)
    fig, ax = plt.subplots(figsize=(7.5, 0.5 + 0.35 * (len(rows) + 1)))
    ax.axis("off")
    cells = [[r[0], *[f"{x:.3g}" for x in r[1:]]] for r in rows]
    t = ax.table(cellText=cells, colLabels=["intrinsics map", "syn. EPE (mm)", "syn. depth MAE (mm)",
                                            "wave trans. MSE (mm$^2$)", "wave rot. F"], loc="center")
    t.auto_set_font_size(False)
    t.set_fontsize(8)
    t.scale(1.0, 1.3)
    ax.set_title("intrinsics-map ablation", fontsize=10)
    return fig


def write_all(folder: Path, result: dict[str, Any], records: dict[str, list[dict]],
              picture: np.ndarray | None = None) -> dict[str, Any]:
    """Write the CSV tables and PNG figures (and the side-by-side ``picture``) into ``folder``; return the
    figures by name (for MLflow)."""
    folder = Path(folder)
    figs: dict[str, Any] = {}
    w = result.get("waving")
    if w:
        keys = ["translation_mse", "translation_mse_median", "rotation_fro", "rotation_fro_median"]
        _write_csv(folder / "waving_errors.csv", ["method", *keys],
                   [[m, *[w[m][k] for k in keys]] for m in ("direct", "estimator")])
        _write_csv(folder / "waving_pairs.csv", ["method", "video", "object", "t", "trans_sq_mm2", "rot_fro", "fit_ok"],
                   [[m, r["video"], r["object"], r["t"], r["trans_sq_mm2"], r["rot_fro"], int(r["fit_ok"])]
                    for m, rs in records.items() for r in rs])
        figs["errors"] = bar_figure(w)
    c = result.get("robustness")
    if c:
        _write_csv(folder / "robustness.csv", ["std_mm", "direct_translation_mse", "estimator_translation_mse",
                                              "direct_rotation_fro", "estimator_rotation_fro"],
                   [[s, c["direct"]["translation_mse"][i], c["estimator"]["translation_mse"][i],
                     c["direct"]["rotation_fro"][i], c["estimator"]["rotation_fro"][i]]
                    for i, s in enumerate(c["std_mm"])])
        figs["robustness"] = robustness_figure(c)
    s = result.get("synthetic")
    if s:
        keys = ("depth_mm_mean", "depth_mm_rmse", "depth_mm_median", "motion_epe_mm_mean", "motion_epe_mm_median")
        _write_csv(folder / "synthetic.csv", ["method", *keys], [[m, *[s[m][k] for k in keys]]
                                                                for m in ("direct", "estimator")])
    a = result.get("ablation")
    if a:
        _write_csv(folder / "ablation.csv", ["variant", *ABLATION_COLUMNS], ablation_rows(a))
        figs["ablation"] = ablation_figure(a)
    for name, fig in figs.items():
        fig.savefig(folder / f"{name}.png", dpi=120)
    if picture is not None:
        plt.imsave(folder / "side_by_side.png", picture)
    return figs


def _upscaled(rgb: np.ndarray, lab, K: np.ndarray, s: int):
    """rgb, field, valid and K of a label at ``s`` times the resolution (so arrows are drawn finely)."""
    import cv2

    from motionfield.geometry import resize_K

    if s == 1:
        return rgb, lab.field, lab.valid, K
    h, w = rgb.shape[:2]
    up = (w * s, h * s)
    field = np.stack([cv2.resize(c, up, interpolation=cv2.INTER_NEAREST) for c in lab.field])
    valid = cv2.resize(lab.valid.astype(np.uint8), up, interpolation=cv2.INTER_NEAREST).astype(bool)
    return cv2.resize(rgb, up, interpolation=cv2.INTER_LINEAR), field, valid, resize_K(K, (h, w), (h * s, w * s))


def _titled(img: np.ndarray, title: str) -> np.ndarray:
    import cv2

    bar = np.full((18, img.shape[1], 3), 255, np.uint8)
    cv2.putText(bar, title, (4, 13), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([bar, img])


def side_by_side(wv, kept: dict[str, list], ec) -> tuple[np.ndarray, np.ndarray]:
    """Rows of [rgb | direct | estimator | ground truth] motion fields over one waving video.

    Returns a picture of a few frames (``H',W',3`` uint8) and the mp4 frames (``F,H',W',3`` uint8)."""
    v = wv.video
    pairs = wv.pairs[:len(kept["estimator"])][:ec.figures.max_frames]
    gt = OracleLabeler() if v.depth_clean is not None else None
    truth = [gt.label(v, p.t, p.t2, p.mask, None, obj=ec.waving.object) for p in pairs] if gt else []
    ref = truth if truth else kept["estimator"][:len(pairs)]
    scale = motion_scale(np.stack([r.field for r in ref]), np.stack([r.valid for r in ref]))
    fr = ec.figures
    s = fr.upscale

    def draw(lab, t):
        rgb, field, valid, K = _upscaled(v.rgb[t], lab, v.K, s)
        return overlay_field(rgb, field, valid, K, scale=scale, arrow_step_px=fr.arrow_step_px * s,
                             arrow_gain=fr.arrow_gain)

    names = ["rgb", "direct", "estimator"] + (["ground truth"] if truth else [])
    rows = []
    for i, p in enumerate(pairs):
        row = [_upscaled(v.rgb[p.t], kept["direct"][i], v.K, s)[0], draw(kept["direct"][i], p.t),
               draw(kept["estimator"][i], p.t)]
        if truth:
            row.append(draw(truth[i], p.t))
        rows.append([_titled(im, f"{n} t={p.t}" if n == "rgb" else n) for im, n in zip(row, names)])
    frames = np.stack([image_grid([r]) for r in rows])
    pick = np.linspace(0, len(rows) - 1, min(4, len(rows))).astype(int)
    return image_grid([rows[i] for i in pick]), frames
