"""report.html of a sweep, drawn only from DIR/results.parquet and DIR/summary.json.

Self-contained like a run's report (figures embedded as base64 PNG, matplotlib's Agg
canvas): per-world bars with the across-world mean and its 95% CI for reduction, LLR,
delay error, recall at 1 s and false alarms per minute; reduction against delay; reduction
against model size (where a size knob was swept); the predictors compared (mixture, ridge,
batch Gaussian mixture, naive) and the anticipators (credit, TD, looming). The verdicts
follow the rule written in summary.json (:data:`flowahead.evaluation.sweep_stats.RULE`).
"""

from __future__ import annotations

import html
import os
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from flowahead.anticipation.anticipator import ANTICIPATOR_NAMES
from flowahead.evaluation.figures import save_figure
from flowahead.evaluation.report import REPORT_CSS, figure_html, html_table
from flowahead.files import atomic_path, read_json

REPORT_HTML = "report.html"
WORLD_METRICS = (
    ("reduction_with_action", "relative AEPE reduction, with action", "mean"),
    ("llr_with_action", "log-likelihood ratio vs naive", "mean"),
    ("delay_abs_error_frames", "|delay error| (frames)", "mean"),
    ("recall_at_1s", "recall at 1 s (pooled)", "pooled"),
    ("false_alarms_per_min", "false alarms per minute", "mean"),
)
METHODS = (
    ("reduction_with_action", "mixture, action"),
    ("reduction_without_action", "mixture, no action"),
    ("reduction_ridge_with_action", "ridge, action"),
    ("reduction_ridge_without_action", "ridge, no action"),
    ("reduction_batch_gmm_with_action", "batch GMM, action"),
    ("reduction_batch_gmm_without_action", "batch GMM, no action"),
)
MAX_CONDITIONS = 8


def _label(cond: dict[str, Any]) -> str:
    return ", ".join(f"{k}={'n/a' if v is None else v}" for k, v in cond.items()) or "all cells"


def _point(entry: dict[str, Any], metric: str) -> tuple[float, float, float] | None:
    """(value, lower, upper) of a condition's metric, or None."""
    m = entry.get("metrics", {}).get(metric)
    if not m:
        return None
    value = m.get("mean", m.get("pooled"))
    if value is None:
        return None
    lo, hi = m["ci95"] if m.get("ci95") else (value, value)
    return float(value), float(lo), float(hi)


def _condition_mask(table, cond: dict[str, Any]):
    mask = np.ones(len(table), bool)
    for k, v in cond.items():
        col = table[k]
        mask &= col.isna().to_numpy() if v is None else (col == v).to_numpy()
    return mask


def per_world_figure(table, summary: dict[str, Any]) -> Figure | None:
    """One panel per metric: a bar per world and condition, then the mean with its CI."""
    import pandas as pd

    conds = [c for c in summary["conditions"] if c.get("metrics")][:MAX_CONDITIONS]
    if not conds:
        return None
    ok = table[table["status"] == "ok"]
    worlds = list(dict.fromkeys(ok["world"].astype(str)))
    fig = Figure(figsize=(max(7.0, 0.5 * (len(worlds) + 1) * len(conds) + 3), 13))
    width = 0.8 / len(conds)
    for i, (metric, title, kind) in enumerate(WORLD_METRICS):
        ax = fig.add_subplot(len(WORLD_METRICS), 1, i + 1)
        if all(_point(c, metric) is None for c in conds):
            ax.text(
                0.5,
                0.5,
                "not measured in these cells",
                ha="center",
                va="center",
                transform=ax.transAxes,
                color="#777",
            )
        for j, c in enumerate(conds):
            part = ok[_condition_mask(ok, c["condition"])]
            if metric == "delay_abs_error_frames":
                values = pd.to_numeric(part["delay_error_frames"], errors="coerce").abs()
            elif metric in part.columns:
                values = pd.to_numeric(part[metric], errors="coerce")
            else:
                continue
            by_world = values.groupby(part["world"].astype(str)).mean()
            x = np.arange(len(worlds)) + (j - (len(conds) - 1) / 2) * width
            ax.bar(
                x,
                [by_world.get(w, np.nan) for w in worlds],
                width,
                label=_label(c["condition"]),
                color=f"C{j}",
            )
            p = _point(c, metric)
            if p is not None:
                ax.bar(
                    len(worlds) + x[0],
                    p[0],
                    width,
                    color=f"C{j}",
                    yerr=[[p[0] - p[1]], [p[2] - p[0]]],
                    capsize=3,
                    hatch="//",
                )
        # the aggregate's label on three short lines: one line ran into the last world's
        ax.set_xticks(range(len(worlds) + 1), [*worlds, f"all\n{kind}\n95% CI"])
        ax.set_title(title, fontsize=10)
        ax.axhline(0, color="k", lw=0.5)
    fig.axes[0].legend(fontsize=7, loc="best")
    fig.supxlabel("world")
    fig.tight_layout()
    return fig


def _ci_line(ax, pts, style: str, color: str, label: str) -> bool:
    """A line through points (x, (value, lower, upper)) with their CIs as error bars;
    False (nothing drawn) without points."""
    if not pts:
        return False
    x = np.array([a for a, _ in pts])
    v = np.array([b for _, b in pts])
    ax.errorbar(
        x,
        v[:, 0],
        yerr=[v[:, 0] - v[:, 1], v[:, 2] - v[:, 0]],
        fmt=style,
        color=color,
        capsize=3,
        label=label,
    )
    return True


def reduction_vs_delay_figure(summary: dict[str, Any]) -> Figure | None:
    """Mean reduction (95% CI) with and without action against the actuation delay."""
    conds = [c for c in summary["conditions"] if c.get("metrics")]
    delays = {c["condition"].get("delay_s") for c in conds} - {None}
    if len(delays) < 2:
        return None
    groups: dict[str, list[dict[str, Any]]] = {}
    for c in conds:
        if c["condition"].get("delay_s") is None:
            continue
        rest = {k: v for k, v in c["condition"].items() if k != "delay_s"}
        groups.setdefault(_label(rest), []).append(c)
    fig = Figure(figsize=(7, 4.5))
    ax = fig.add_subplot(1, 1, 1)
    for i, (label, items) in enumerate(list(groups.items())[:MAX_CONDITIONS]):
        items.sort(key=lambda c: c["condition"]["delay_s"])
        for metric, style, tag in (
            ("reduction_with_action", "-o", "with action"),
            ("reduction_without_action", "--s", "without action"),
        ):
            pts = [(c["condition"]["delay_s"], _point(c, metric)) for c in items]
            pts = [(d, p) for d, p in pts if p is not None]
            _ci_line(ax, pts, style, f"C{i}", f"{tag}; {label}")
    ax.set_xlabel("actuation delay (s)")
    ax.set_ylabel("relative AEPE reduction (mean, 95% CI)")
    ax.axhline(0, color="k", lw=0.5)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


SIZE_KNOBS = ("size_scale", "novelty_level", "max_components", "prune")
SIZE_PANELS = (
    ("reduction", "relative AEPE reduction vs naive", "linear"),
    ("llr", "log-likelihood ratio vs naive (nats/frame)", "symlog"),
    ("mass_share90", "share of components holding 90% of the mass", "linear"),
)


def model_size_figure(table, summary: dict[str, Any]) -> Figure | None:
    """The paper's figure of reduction against model density, across worlds: for each
    series (the conditions but the size knobs, e.g. the preset) and each size, the median
    number of components over the worlds against the mean reduction, log-likelihood ratio
    and mass share (95% CIs), with and without action, each world's cell a faint dot. None
    unless a size knob was swept."""
    import pandas as pd

    columns = summary.get("condition_columns", [])
    if not any(k in columns for k in SIZE_KNOBS):
        return None
    ok = table[table["status"] == "ok"]
    series: dict[str, list[dict[str, Any]]] = {}
    for c in summary["conditions"]:
        if c.get("metrics"):
            rest = {k: v for k, v in c["condition"].items() if k not in SIZE_KNOBS}
            series.setdefault(_label(rest), []).append(c)
    fig = Figure(figsize=(14, 4.5))
    drawn = False
    for i, (metric, title, scale) in enumerate(SIZE_PANELS):
        ax = fig.add_subplot(1, len(SIZE_PANELS), i + 1)
        for j, (label, items) in enumerate(list(series.items())[:MAX_CONDITIONS]):
            for side, style in (("with_action", "-o"), ("without_action", "--s")):
                pts = []
                for c in items:
                    cells = ok[_condition_mask(ok, c["condition"])]
                    k = pd.to_numeric(cells.get(f"n_components_{side}"), errors="coerce")
                    y = pd.to_numeric(cells.get(f"{metric}_{side}"), errors="coerce")
                    v = _point(c, f"{metric}_{side}")
                    if v is None or k is None or not k.notna().any():
                        continue
                    pts.append((float(k.median()), v))
                    ax.plot(k, y, style[-1], color=f"C{j}", alpha=0.2, ms=3)
                pts.sort()
                drawn |= _ci_line(ax, pts, style, f"C{j}", f"{label}, {side.replace('_', ' ')}")
        if metric == "reduction":
            ax.axhline(0.5, color="k", lw=0.8, ls=":", label="paper: about half")
        if metric == "mass_share90":
            ax.axhspan(0.0, 0.15, color="#ccc", alpha=0.4, label="paper: under 10-15%")
        ax.axhline(0, color="k", lw=0.5)
        ax.set_xscale("log")
        ax.set_yscale(scale)
        ax.set_xlabel("components (median over worlds; dots: each world)")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3, which="both")
    fig.axes[0].legend(fontsize=7)
    fig.tight_layout()
    return fig if drawn else None


def _grouped_bars(ax, summary, metrics, *, title: str) -> bool:
    conds = [c for c in summary["conditions"] if c.get("metrics")][:MAX_CONDITIONS]
    drawn = False
    width = 0.8 / max(len(conds), 1)
    for j, c in enumerate(conds):
        pts = [_point(c, m) for m, _ in metrics]
        x = np.arange(len(metrics)) + (j - (len(conds) - 1) / 2) * width
        v = np.array([p if p is not None else (np.nan,) * 3 for p in pts], float)
        if np.isfinite(v[:, 0]).any():
            drawn = True
        ax.bar(
            x,
            v[:, 0],
            width,
            yerr=[v[:, 0] - v[:, 1], v[:, 2] - v[:, 0]],
            capsize=3,
            color=f"C{j}",
            label=_label(c["condition"]),
        )
    ax.set_xticks(range(len(metrics)), [name for _, name in metrics], rotation=20, fontsize=8)
    ax.set_title(title, fontsize=10)
    ax.axhline(0, color="k", lw=0.5)
    ax.legend(fontsize=7)
    return drawn


def methods_figure(summary: dict[str, Any]) -> Figure | None:
    """Mean reduction (95% CI) of each predictor; the naive predictor is 0 by definition."""
    fig = Figure(figsize=(9, 4.5))
    ax = fig.add_subplot(1, 1, 1)
    ok = _grouped_bars(ax, summary, METHODS, title="relative AEPE reduction vs naive (= 0)")
    fig.tight_layout()
    return fig if ok else None


def anticipators_figure(summary: dict[str, Any]) -> Figure | None:
    """Pooled recall at 1 s and PR-AUC (2 s) of each anticipator (95% CI)."""
    fig = Figure(figsize=(10, 4.5))
    any_drawn = False
    for i, (metric, title) in enumerate(
        (("recall_at_1s", "recall at 1 s (pooled)"), ("pr_auc_2s", "PR-AUC 2 s (pooled)"))
    ):
        ax = fig.add_subplot(1, 2, i + 1)
        names = [(f"{a}_{metric}", a) for a in ANTICIPATOR_NAMES]
        any_drawn |= _grouped_bars(ax, summary, names, title=title)
    fig.tight_layout()
    return fig if any_drawn else None


def _ci(m: dict[str, Any] | None) -> str:
    if not m:
        return "n/a"
    value = m.get("mean", m.get("pooled"))
    if value is None:
        return "n/a"
    ci = m.get("ci95")
    return f"{value:.3g} [{ci[0]:.3g}, {ci[1]:.3g}]" if ci else f"{value:.3g}"


def summary_rows(summary: dict[str, Any]) -> list[list[Any]]:
    """One row per condition: worlds, failures, the headline metrics with CIs, verdict."""
    rows = []
    for c in summary["conditions"]:
        m = c.get("metrics", {})
        rows.append(
            [
                _label(c["condition"]),
                c.get("n_worlds", 0),
                c["n_failed"],
                _ci(m.get("reduction_with_action")),
                _ci(m.get("reduction_without_action")),
                c.get("action_verdict", "n/a"),
                _ci(m.get("llr_with_action")),
                _ci(m.get("delay_abs_error_frames")),
                _ci(m.get("recall_at_1s")),
                _ci(m.get("false_alarms_per_min")),
                _ci(m.get("pr_auc_2s")),
                c.get("n_bumps", 0),
            ]
        )
    return rows


SUMMARY_HEADER = [
    "condition",
    "worlds",
    "failed",
    "reduction, action",
    "reduction, no action",
    "action",
    "LLR, action",
    "|delay error| (frames)",
    "recall 1 s (pooled)",
    "false alarms/min",
    "PR-AUC 2 s (pooled)",
    "bumps",
]

FIGURES = (
    (
        "sweep_per_world.png",
        "Per world",
        "Bars: each world's value per condition; hatched: "
        "the mean over worlds (recall: pooled over bumps) with its 95% bootstrap CI.",
        lambda t, s: per_world_figure(t, s),
    ),
    (
        "sweep_reduction_vs_delay.png",
        "Reduction against delay",
        "Mean relative AEPE "
        "reduction over worlds with its 95% CI, with and without the action, per actuation delay.",
        lambda t, s: reduction_vs_delay_figure(s),
    ),
    (
        "sweep_model_size.png",
        "Reduction against model size",
        "The paper's figure of error reduction against model density, over worlds: each "
        "point is one size setting (size scale, novelty level, cap or pruning), at the median "
        "number of components over worlds, with the mean and 95% CI of the relative AEPE "
        "reduction, the log-likelihood ratio against naive (symmetric log scale) and the "
        "share of components that hold 90% of the mass (the paper: fewer than 10-15%); "
        "solid with action, dashed without; faint dots: each world's cell.",
        lambda t, s: model_size_figure(t, s),
    ),
    (
        "sweep_methods.png",
        "Predictors compared",
        "Mean relative AEPE reduction against the "
        "naive predictor (0 by definition) with 95% CIs: the online mixture, ridge regression "
        "and the batch Gaussian mixture, each with and without the action.",
        lambda t, s: methods_figure(s),
    ),
    (
        "sweep_anticipators.png",
        "Anticipators compared",
        "Recall at 1 s and PR-AUC (2 s) of "
        "credit assignment, TD(lambda) and looming, pooled over the bumps, 95% CIs.",
        lambda t, s: anticipators_figure(s),
    ),
)


def build_sweep_report(out: str | os.PathLike[str]) -> Path:
    """Draw the sweep's figures beside DIR/report.html and write it; return its path."""
    import pandas as pd

    out = Path(out)
    table = pd.read_parquet(out / "results.parquet")
    summary = read_json(out / "summary.json")
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        "<title>flowahead sweep</title>",
        f"<style>{REPORT_CSS}</style></head><body>",
        "<h1>flowahead sweep</h1>",
        f"<p class='muted'>{len(table)} cells, {int((table['status'] == 'ok').sum())} finished"
        f"; conditions by {html.escape(', '.join(summary['condition_columns']) or 'none')}; "
        f"CIs: {summary['bootstrap']['n_boot']} bootstrap resamples of the worlds.</p>",
        "<h2>Summary (mean over worlds, 95% CI)</h2>",
        html_table(SUMMARY_HEADER, summary_rows(summary)),
        f"<p><b>Verdict rule.</b> {html.escape(summary['rule'])}. "
        f"<b>Pooling.</b> {html.escape(summary['pooling'])}.</p>",
    ]
    failed = summary.get("cells", {}).get("failed", [])
    if failed:
        parts.append("<h2>Failed cells</h2>")
        rows = [[f["key"], _label(f["labels"]), f.get("error") or ""] for f in failed]
        parts.append(html_table(["cell (DIR/cells/KEY/error.txt)", "labels", "error"], rows))
    unfinished = summary.get("cells", {}).get("unfinished", [])
    if unfinished:
        parts.append(
            f"<h2>Cells not finished ({len(unfinished)})</h2><p>Left out of every table and "
            "figure above (the tables were collected while they had not run).</p>"
        )
        parts.append(html_table(["labels"], [[_label(u)] for u in unfinished]))
    parts.append("<h2>Figures</h2>")
    for filename, heading, caption, draw in FIGURES:
        fig = draw(table, summary)
        if fig is None:
            (out / filename).unlink(missing_ok=True)
            continue
        parts.append(figure_html(save_figure(fig, out / filename), heading, caption))
    parts.append(
        "<p class='muted'>Beside this report: <a href='summary.json'>summary.json</a>, "
        "<a href='results.parquet'>results.parquet</a> (one row per cell) and each cell's "
        "run folder under cells/.</p></body></html>"
    )
    with atomic_path(out / REPORT_HTML) as tmp:
        tmp.write_text("\n".join(parts), encoding="utf-8")
    return out / REPORT_HTML
