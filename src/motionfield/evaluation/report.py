"""Stage ``report``: every evaluation's metrics -> ``reports/summary.md`` (+ plots) and ``metrics/summary.json``.

Tables (paper layout):
- success rate per task and method with 95% Wilson intervals, and the mean over tasks (Figure 6 right);
- the policy ablation on the fine-grained tasks (Table 2: w/o diffusion, w/o diffusion masking, w/o mask
  augmentation, full);
- path progress and deviation from the demonstrations, steps to success and control rate per task and method;
- the estimator evaluation (waving set, translation MSE and rotation error, estimator vs direct) when
  ``metrics/estimator.json`` exists.

``metrics/summary.json`` (DVC metrics) nests ``{task: {method: {success_rate, ...}}}`` so ``dvc metrics show``
lists ``<task>.<method>.success_rate``; ``mean.<method>.success_rate`` is the mean over the tasks the method was
evaluated on, ``ablation.<method>.success_rate`` the pooled rate over ``report.ablation_tasks``.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from motionfield.evaluation.config import ReportConfig
from motionfield.evaluation.stats import EVAL_FORMAT_VERSION, wilson_interval
from motionfield.io import atomic_path, save_json


class MetricsFileError(ValueError):
    """An evaluation metrics file is unreadable or of another format (the message names the file)."""


@dataclass
class Evaluations:
    """All evaluation records: ``records[task][method]`` = the metrics file's dict; tasks / methods in order."""

    records: dict[str, dict[str, dict[str, Any]]]
    tasks: list[str]
    methods: list[str]
    labels: dict[str, str]

    def get(self, task: str, method: str) -> dict[str, Any] | None:
        return self.records.get(task, {}).get(method)


# ------------------------------------------------------------------------------------------------ reading
def read_metrics_file(path: Path) -> dict[str, Any]:
    try:
        d = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise MetricsFileError(f"{path}: cannot read evaluation metrics ({err})") from None
    if not isinstance(d, dict) or d.get("format_version") != EVAL_FORMAT_VERSION:
        raise MetricsFileError(f"{path}: not an evaluation metrics file of format version {EVAL_FORMAT_VERSION}")
    for k in ("task", "method", "episodes", "successes"):
        if k not in d:
            raise MetricsFileError(f"{path}: missing key {k!r}")
    return d


def collect(eval_dir: Path, rc: ReportConfig) -> Evaluations:
    """Read ``<eval_dir>/<task>/<method>.json``; order tasks and methods as ``rc`` lists them, others after."""
    records: dict[str, dict[str, dict[str, Any]]] = {}
    labels: dict[str, str] = {}
    for f in sorted(Path(eval_dir).glob("*/*.json")):
        d = read_metrics_file(f)
        if (d["task"], d["method"]) != (f.parent.name, f.stem):
            raise MetricsFileError(f"{f}: holds task/method {d['task']}/{d['method']}, not {f.parent.name}/{f.stem}")
        records.setdefault(d["task"], {})[d["method"]] = d
        labels[d["method"]] = d.get("method_label") or d["method"]
    found_tasks = set(records)
    tasks = [t for t in rc.tasks if t in found_tasks] + sorted(found_tasks - set(rc.tasks))
    found_methods = {m for r in records.values() for m in r}
    listed = list(dict.fromkeys(rc.main_methods + rc.ablation_methods))
    methods = [m for m in listed if m in found_methods] + sorted(found_methods - set(listed))
    return Evaluations(records, tasks, methods, labels)


# ------------------------------------------------------------------------------------------------ numbers
def pooled(ev: Evaluations, method: str, tasks: list[str]) -> dict[str, Any] | None:
    """Pooled success over ``tasks`` (episodes summed) with its Wilson interval, and the mean of the per-task
    rates; None when the method was evaluated on none of them."""
    recs = [ev.get(t, method) for t in tasks]
    recs = [r for r in recs if r is not None]
    if not recs:
        return None
    k, n = sum(int(r["successes"]) for r in recs), sum(int(r["episodes"]) for r in recs)
    lo, hi = wilson_interval(k, n)
    return {"success_rate": float(np.mean([r["success_rate"] for r in recs])), "pooled_success_rate": k / n,
            "ci95_low": lo, "ci95_high": hi, "episodes": n, "tasks": len(recs)}


def summary_json(ev: Evaluations, rc: ReportConfig) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for t in ev.tasks:
        for m, r in ev.records[t].items():
            lo, hi = r.get("success_ci95", wilson_interval(int(r["successes"]), int(r["episodes"])))
            entry = {"success_rate": float(r["success_rate"]), "ci95_low": float(lo), "ci95_high": float(hi),
                     "episodes": int(r["episodes"])}
            for k in ("path_deviation_mm", "steps_to_success", "control_rate_hz"):
                if r.get(k) is not None:
                    entry[k] = float(r[k])
            out.setdefault(t, {})[m] = entry
    means = {m: p for m in ev.methods if (p := pooled(ev, m, ev.tasks)) is not None}
    out["mean"] = {m: {"success_rate": p["success_rate"], "tasks": p["tasks"]} for m, p in means.items()}
    abl = ablation_rows(ev, rc)
    if abl:
        out["ablation"] = {m: {"success_rate": p["pooled_success_rate"], "ci95_low": p["ci95_low"],
                               "ci95_high": p["ci95_high"], "episodes": p["episodes"]} for m, p in abl}
    return out


def ablation_rows(ev: Evaluations, rc: ReportConfig) -> list[tuple[str, dict[str, Any]]]:
    """(method, pooled over ``rc.ablation_tasks``) for each ablation method evaluated there; empty unless one of
    the ablations ran (the full method alone, the list's last, e.g. the tiny preset's ``ours``, is no ablation)."""
    rows = [(m, p) for m in rc.ablation_methods if (p := pooled(ev, m, rc.ablation_tasks)) is not None]
    return rows if any(m != rc.ablation_methods[-1] for m, _ in rows) else []


# ------------------------------------------------------------------------------------------------ markdown
def _pct(x: float | None) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.0f}%"


def _num(x: Any, fmt: str = "{:.1f}") -> str:
    return "–" if x is None else fmt.format(float(x))


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return lines + ["| " + " | ".join(r) + " |" for r in rows]


def success_table(ev: Evaluations, methods: list[str]) -> list[str]:
    """Task rows x method columns of 'rate [low, high] (k/n)', then the mean over tasks."""
    rows = []
    for t in ev.tasks:
        row = [t]
        for m in methods:
            r = ev.get(t, m)
            if r is None:
                row.append("–")
                continue
            lo, hi = r["success_ci95"]
            row.append(f"**{_pct(r['success_rate'])}** [{_pct(lo)}, {_pct(hi)}] ({r['successes']}/{r['episodes']})")
        rows.append(row)
    mean_row = ["**mean over tasks**"]
    for m in methods:
        p = pooled(ev, m, ev.tasks)
        mean_row.append("–" if p is None else f"**{_pct(p['success_rate'])}** ({p['tasks']} tasks)")
    rows.append(mean_row)
    return _table(["task"] + [ev.labels.get(m, m) for m in methods], rows)


def ablation_table(ev: Evaluations, rc: ReportConfig) -> list[str]:
    rows = [[ev.labels.get(m, m), f"**{_pct(p['pooled_success_rate'])}** [{_pct(p['ci95_low'])}, "
             f"{_pct(p['ci95_high'])}] ({p['episodes']} episodes)"] for m, p in ablation_rows(ev, rc)]
    return _table(["setting", "success"], rows) if rows else []


def detail_table(ev: Evaluations, methods: list[str]) -> list[str]:
    rows = []
    for t in ev.tasks:
        for m in methods:
            r = ev.get(t, m)
            if r is None:
                continue
            rows.append([t, ev.labels.get(m, m), _pct(r["success_rate"]), _num(r.get("path_progress"), "{:.2f}"),
                         _num(r.get("path_deviation_mm")), _num(r.get("final_goal_error_mm")),
                         _num(r.get("steps_to_success")), _num(r.get("control_rate_hz")), _num(r.get("loop_rate_hz")),
                         _pct(r.get("hold_fraction")), _num(r.get("action_cosine"), "{:.2f}"),
                         _num(r.get("action_gain"), "{:.2f}")])
    return _table(["task", "method", "success", "path progress", "path dev. (mm)", "final goal err. (mm)",
                   "steps to success", "control rate (Hz)", "loop rate (Hz)", "holds", "action cos", "action gain"],
                  rows)


def final_state_table(ev: Evaluations, methods: list[str]) -> list[str]:
    """Per task and method, the median over episodes of each of the task's own end-of-episode figures
    (``per_episode[i].task_metrics`` without ``success``; e.g. rotate: goal distance, tilt, yaw error): which of
    the success check's conditions the episodes miss."""
    rows = []
    for t in ev.tasks:
        for m in methods:
            r = ev.get(t, m)
            eps = [e.get("task_metrics", {}) for e in (r or {}).get("per_episode", [])]
            names = sorted({k for e in eps for k in e if k != "success"})
            if not names:
                continue
            med = {k: float(np.median([e[k] for e in eps if k in e])) for k in names}
            rows.append([t, ev.labels.get(m, m), ", ".join(f"{k} {v:.3g}" for k, v in med.items())])
    return _table(["task", "method", "median over episodes at the end"], rows) if rows else []


def estimator_section(est: dict[str, Any] | None, path: str) -> list[str]:
    """Waving-set errors (mean and median over frame pairs, gripper frame) estimator vs direct, the reductions,
    the synthetic-test errors, and every other scalar in a collapsed table."""
    if est is None:
        return [f"_No estimator evaluation (`{path}` absent)._"]
    flat = _flatten(est)
    lines: list[str] = []
    trim = flat.get("waving.trim_fraction", 0.01)
    rows = [[label, _num(flat.get(f"waving.direct.{k}"), "{:.3g}"), _num(flat.get(f"waving.estimator.{k}"), "{:.3g}"),
             _pct(flat.get(f"waving.{red}")) if red else "–"]
            for label, k, red in (("translation MSE (mm²), mean", "translation_mse", "translation_mse_reduction"),
                                  ("translation MSE (mm²), median", "translation_mse_median",
                                   "translation_mse_median_reduction"),
                                  (f"translation MSE (mm²), mean without each method's worst {100 * trim:.3g}%",
                                   "translation_mse_trimmed", "translation_mse_trimmed_reduction"),
                                  ("rotation ‖R − R_gt‖_F, mean", "rotation_fro", "rotation_fro_reduction"),
                                  ("rotation ‖R − R_gt‖_F, median", "rotation_fro_median", None))
            if flat.get(f"waving.direct.{k}") is not None or flat.get(f"waving.estimator.{k}") is not None]
    if rows:
        lines += _table(["waving set (gripper frame)", "direct", "estimator (ours)", "reduction"], rows)
        red = flat.get("waving.translation_mse_reduction")
        if red is not None:
            lo, hi = (flat.get(f"waving.translation_mse_reduction_ci95.{b}") for b in ("lo", "hi"))
            ci = (f", 95% interval {_pct(lo)} to {_pct(hi)} over the videos"
                  if lo is not None and hi is not None and np.isfinite([lo, hi]).all() else "")
            lines += ["", f"Translation MSE reduction vs direct: **{_pct(red)}**{ci} (paper claim: > 50%)."]
        same = [(what, flat.get(f"waving.decomposition.same_lookup.{k}.translation_mse_reduction"))
                for what, k in (("the tracker's tracks", "tracker"), ("the simulator's exact tracks", "exact_tracks"))]
        if any(v is not None for _, v in same):
            lines += ["", "Against a direct method that reads the depth as the estimator labeler does (like for like): "
                      + ", ".join(f"{_pct(v)} with {what}" for what, v in same if v is not None) + "."]
        lines.append("")
    syn = sorted({k.split(".", 2)[2] for k in flat if k.startswith(("synthetic.direct.", "synthetic.estimator."))
                  and k.count(".") == 2})
    if syn:
        lines += _table(["synthetic test split", "direct", "estimator (ours)"],
                        [[k, _num(flat.get(f"synthetic.direct.{k}"), "{:.4g}"),
                          _num(flat.get(f"synthetic.estimator.{k}"), "{:.4g}")] for k in syn])
        lines.append("")
    rest = {k: v for k, v in flat.items() if not k.startswith(("waving.", "synthetic.")) or ".per_object." in k}
    if rest:
        lines += ["<details><summary>all other estimator figures</summary>", ""]
        lines += _table(["key", "value"], [[k, _num(v, "{:.4g}")] for k, v in sorted(rest.items())])
        lines += ["", "</details>"]
    return lines


def _flatten(d: Any, prefix: str = "") -> dict[str, float]:
    out: dict[str, float] = {}
    if isinstance(d, dict):
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}{k}."))
    elif isinstance(d, (int, float)) and not isinstance(d, bool):
        out[prefix[:-1]] = float(d)
    return out


# ------------------------------------------------------------------------------------------------ plots
def plot_success(ev: Evaluations, methods: list[str]):
    """Grouped bars: success per task (and the mean) for each method, Wilson 95% whiskers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = ev.tasks + ["mean"]
    fig, ax = plt.subplots(figsize=(1.6 + 1.3 * len(groups), 3.4))
    width = 0.8 / max(len(methods), 1)
    for j, m in enumerate(methods):
        vals, lo, hi = [], [], []
        for t in ev.tasks:
            r = ev.get(t, m)
            v = np.nan if r is None else r["success_rate"]
            ci = (v, v) if r is None else r["success_ci95"]
            vals.append(v)
            lo.append(v - ci[0])
            hi.append(ci[1] - v)
        p = pooled(ev, m, ev.tasks)
        vals.append(np.nan if p is None else p["success_rate"])
        lo.append(0.0)
        hi.append(0.0)
        x = np.arange(len(groups)) + (j - (len(methods) - 1) / 2) * width
        ax.bar(x, vals, width, yerr=np.clip(np.nan_to_num([lo, hi]), 0.0, None), capsize=2, label=ev.labels.get(m, m))
    ax.set_xticks(np.arange(len(groups)), groups)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success rate")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout()
    return fig


def plot_ablation(ev: Evaluations, rc: ReportConfig):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = ablation_rows(ev, rc)
    if not rows:
        return None
    fig, ax = plt.subplots(figsize=(4.5, 0.5 + 0.45 * len(rows)))
    y = np.arange(len(rows))
    v = np.array([p["pooled_success_rate"] for _, p in rows])
    err = np.clip([[vv - p["ci95_low"], p["ci95_high"] - vv] for vv, (_, p) in zip(v, rows)], 0.0, None).T
    ax.barh(y, v, xerr=err, capsize=2, color="tab:gray")
    ax.set_yticks(y, [ev.labels.get(m, m) for m, _ in rows], fontsize=7)
    ax.set_xlim(0, 1.05)
    ax.set_xlabel(f"success rate ({', '.join(rc.ablation_tasks)})")
    fig.tight_layout()
    return fig


def plot_estimator(est: dict[str, Any] | None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    flat = _flatten(est or {})
    pairs = [(name, flat.get(f"waving.direct.{k}"), flat.get(f"waving.estimator.{k}"))
             for name, k in (("translation MSE", "translation_mse"), ("rotation ‖R−R_gt‖_F", "rotation_fro"))]
    pairs = [p for p in pairs if p[1] is not None and p[2] is not None]
    if not pairs:
        return None
    fig, axes = plt.subplots(1, len(pairs), figsize=(2.6 * len(pairs), 2.6))
    for ax, (name, d, e) in zip(np.atleast_1d(axes), pairs):
        ax.bar([0, 1], [d, e], color=["tab:orange", "tab:blue"])
        ax.set_xticks([0, 1], ["direct", "estimator"])
        ax.set_title(name, fontsize=9)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------------------------------------ the stage
def render_markdown(ev: Evaluations, rc: ReportConfig, est: dict[str, Any] | None, preset: str,
                    plots: dict[str, str]) -> str:
    main = [m for m in rc.main_methods if m in ev.methods]
    others = [m for m in ev.methods if m not in main and m not in rc.ablation_methods]
    lines = ["# motionfield: closed-loop evaluation summary", "",
             f"Preset `{preset}`; simulated tasks, held-out episode seeds, success with 95% Wilson intervals "
             "(k/n episodes).", "",
             "## Success rate per task (paper Figure 6 right)", ""]
    lines += success_table(ev, main + others) if ev.tasks else ["_No evaluations found._"]
    if "success" in plots:
        lines += ["", f"![success by task]({plots['success']})"]
    abl = ablation_table(ev, rc)
    lines += ["", f"## Policy ablation on the fine-grained tasks ({', '.join(rc.ablation_tasks)}; paper Table 2)", ""]
    lines += abl or ["_No ablation ran (the `ablations` and `paper` presets run them: `dvc exp run -S "
                     "experiment=ablations`)._"]
    if "ablation" in plots:
        lines += ["", f"![ablation]({plots['ablation']})"]
    lines += ["", "## Path following and control rate", ""]
    lines += detail_table(ev, ev.methods) if ev.tasks else ["_No evaluations found._"]
    lines += ["", "Path progress: the fraction of the demonstrated path the object got to (mean over episodes; "
              "1 = the path's end; the furthest nearest path pose, orientation unwrapped). Path deviation: mean "
              "distance of the object to the demonstrated path of the episode's layout. "
              "Control rate: 1 / controller compute per step (segmentation + policy + RANSAC/Kabsch + target); "
              "loop rate includes simulation and rendering. Action cos / gain: the commanded object motion against the "
              "ground-truth motion towards the demonstrated path (direction cosine of the displacement of the "
              "object's visible centroid, median magnitude ratio): a diagnostic of the policy's actions. A step "
              "commands `evaluate.control.gain` frames of the predicted motion against one frame of the "
              "demonstrator's, so a policy that predicts the human's motion reads cosine 1 and a gain equal to "
              "the control gain (2 in the tiny and small presets, 1 in the paper preset)."]
    final = final_state_table(ev, ev.methods)
    if final:
        lines += ["", "## Where the episodes end (each task's own success figures)", ""] + final
    lines += ["", "## Estimator evaluation (paper Figure 6 left)", ""]
    lines += estimator_section(est, rc.estimator_metrics)
    if "estimator" in plots:
        lines += ["", f"![estimator]({plots['estimator']})"]
    for p in plots.get("estimator_plots", "").split():
        lines += ["", f"![{Path(p).stem}]({p})"]
    return "\n".join(lines) + "\n"


def run(cfg: Any, ctx: Any) -> dict[str, float]:
    import shutil

    rc: ReportConfig = cfg.report
    ev = collect(ctx.inp(rc.eval_dir), rc)
    est_path = ctx.inp(rc.estimator_metrics)
    est = json.loads(est_path.read_text()) if est_path.exists() else None
    est_plots = sorted(ctx.inp(rc.estimator_plots).glob("*.png")) if ctx.inp(rc.estimator_plots).is_dir() else []
    out_md = ctx.out(rc.out_md)
    main = [m for m in ev.methods if m not in rc.ablation_methods or m in rc.main_methods]
    figs = {"success": plot_success(ev, main) if ev.tasks else None, "ablation": plot_ablation(ev, rc),
            "estimator": None if est_plots else plot_estimator(est)}
    plots: dict[str, str] = {}
    with atomic_path(out_md.parent / "plots", is_dir=True) as tmp:
        tmp.mkdir(parents=True, exist_ok=True)
        for name, fig in figs.items():
            if fig is None:
                continue
            fig.savefig(tmp / f"{name}.png", dpi=110, metadata={"Software": None})
            plots[name] = f"plots/{name}.png"
            ctx.log_figure(fig, f"report/{name}.png")
        if est_plots:
            (tmp / "estimator").mkdir()
            for p in est_plots:
                shutil.copyfile(p, tmp / "estimator" / p.name)
            plots["estimator_plots"] = " ".join(f"plots/estimator/{p.name}" for p in est_plots)
    with atomic_path(out_md) as tmp_md:
        tmp_md.write_text(render_markdown(ev, rc, est, cfg.run.preset, plots))
    summary = summary_json(ev, rc)
    save_json(ctx.out(rc.out_json), summary)
    ctx.log_artifact(out_md)
    return {f"mean.{m}.success_rate": v["success_rate"] for m, v in summary["mean"].items()}
