"""The report's figures, each a function of plain arrays that returns a matplotlib Figure.

The figures follow the paper (Ribes et al., arXiv:1210.1104) and add what a reader of a
simulated run wants to see. Nothing here knows about Recordings or models: the demo passes
arrays, tests pass synthetic ones. Figures are built with the object-oriented API
(``matplotlib.figure.Figure``, Agg canvas), so no global pyplot state is touched.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from matplotlib.ticker import ScalarFormatter

from flowahead.evaluation.figure_data import in_region
from flowahead.files import atomic_path
from flowahead.grid import Grid
from flowahead.io.actions import ACTION_NAMES

# One colour and marker per action, in ACTION_NAMES order; continuous commands are grey.
ACTION_COLORS = ("#7f7f7f", "#2ca02c", "#d62728", "#1f77b4", "#ff7f0e")
ACTION_MARKERS = ("o", "^", "v", "<", ">")
CONTINUOUS_COLOR = "#bcbcbc"
WITH_COLOR, WITHOUT_COLOR, NAIVE_COLOR = "#1f77b4", "#ff7f0e", "#7f7f7f"


def save_figure(fig: Figure, path: str | os.PathLike[str], *, dpi: int = 100) -> Path:
    """Write ``fig`` as PNG atomically and return the path."""
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=dpi, bbox_inches="tight")
    return path


def _valid(points: np.ndarray) -> np.ndarray:
    """Rows of an (n, 2) array without NaN."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    return points[np.all(np.isfinite(points), axis=1)]


def _draw_regions(ax, regions: Sequence[Sequence[float]]) -> None:
    for i, (u0, v0, u1, v1) in enumerate(regions):
        ax.add_patch(Rectangle((u0, v0), u1 - u0, v1 - v0, fill=False, lw=2, ec="k", zorder=5))
        ax.annotate(
            f"R{i + 1}",
            (u1, v1),
            xytext=(3, 3),
            textcoords="offset points",
            fontsize=10,
            weight="bold",
        )


def flow_distribution_figure(
    flow: np.ndarray, regions: Sequence[Sequence[float]], *, cells: np.ndarray | None = None
) -> Figure:
    """Paper figure 1: P(OF_t), every grid cell's flow vector, conditioning regions marked.

    Parameters
    ----------
    flow : ndarray, shape (N, rows, cols, 2)
        Grid flow in pixels per frame (NaN cells ignored).
    regions : sequence of (u0, v0, u1, v1)
        Boxes in flow space used for conditioning in :func:`conditional_change_figure`.
    cells : ndarray of bool, shape (rows, cols), optional
        Cells pooled for the regions (highlighted); all cells when None.
    """
    flow = np.asarray(flow, dtype=float)
    rows, cols = flow.shape[1:3]
    cells = np.ones((rows, cols), bool) if cells is None else np.asarray(cells, bool)
    fig = Figure(figsize=(10, 4.6))
    ax, ax_grid = fig.subplots(1, 2, gridspec_kw={"width_ratios": [2.2, 1]})
    for mask, color, alpha, label in (
        (~cells, "#c7c7c7", 0.35, "other cells"),
        (cells, "#1f77b4", 0.25, "pooled cells"),
    ):
        pts = _valid(flow[:, mask])
        ax.scatter(*pts.T, s=2, c=color, alpha=alpha, lw=0, label=label, rasterized=True)
    _draw_regions(ax, regions)
    ax.set_xlabel("horizontal flow u (px/frame)")
    ax.set_ylabel("vertical flow v (px/frame, down +)")
    ax.set_title("P(OF_t): flow vectors of the grid cells, all frames")
    ax.legend(loc="upper left", markerscale=6, fontsize=8)
    ax.grid(alpha=0.3)
    _flow_limits(ax, _valid(flow[:, cells]))
    # Small map of which cells were pooled, in image layout.
    ax_grid.imshow(cells, cmap="Blues", vmin=0, vmax=1.6)
    ax_grid.set_xticks(range(cols))
    ax_grid.set_yticks(range(rows))
    ax_grid.set_title("pooled grid cells\n(image layout, top row = top of image)", fontsize=9)
    mean_mag = np.nanmean(np.linalg.norm(flow, axis=-1), axis=0)
    for r in range(rows):
        for c in range(cols):
            ax_grid.text(c, r, f"{mean_mag[r, c]:.1f}", ha="center", va="center", fontsize=8)
    ax_grid.set_xlabel("cell text: mean |flow| px/frame", fontsize=8)
    return fig


def _flow_limits(ax, points: np.ndarray) -> None:
    """Axis limits covering 99.5% of the points, so a few outliers do not squash the plot."""
    if len(points) == 0:
        return
    lo = np.percentile(points, 0.25, axis=0)
    hi = np.percentile(points, 99.75, axis=0)
    pad = 0.1 * np.maximum(hi - lo, 1e-3)
    ax.set_xlim(lo[0] - pad[0], hi[0] + pad[0])
    ax.set_ylim(hi[1] + pad[1], lo[1] - pad[1])  # image convention: down is positive v


def conditional_change_figure(
    flow: np.ndarray,
    action: np.ndarray,
    regions: Sequence[Sequence[float]],
    *,
    horizons: Sequence[int] = (1, 2, 5, 10, 15),
    cells: np.ndarray | None = None,
    max_points: int = 1500,
    seed: int = 0,
) -> Figure:
    """Paper figure 2: P(OF_{t+T} - OF_t | OF_t in region), one row per region, one column per T.

    Each point is one (frame, cell) pair whose flow at t lies in the region; it is drawn at
    the change T frames later, coloured and shaped by the action taken at t.

    Parameters
    ----------
    flow : ndarray, shape (N, rows, cols, 2)
    action : ndarray, shape (N,)
        Action index per frame (-1 continuous).
    regions : sequence of (u0, v0, u1, v1)
    horizons : sequence of int
        T in frames.
    cells : ndarray of bool (rows, cols), optional
        Cells pooled (all when None).
    max_points : int
        Random subsample per panel, so that dense panels stay readable.
    """
    flow = np.asarray(flow, dtype=float)
    action = np.asarray(action)
    rows, cols = flow.shape[1:3]
    cells = np.ones((rows, cols), bool) if cells is None else np.asarray(cells, bool)
    rng = np.random.default_rng(seed)
    fig = Figure(figsize=(2.6 * len(horizons) + 1.2, 2.5 * len(regions) + 0.8))
    axes = np.atleast_2d(fig.subplots(len(regions), len(horizons), squeeze=False))
    sub = flow[:, cells]  # (N, k, 2)
    for i, region in enumerate(regions):
        for j, T in enumerate(horizons):
            ax = axes[i, j]
            now, later = sub[:-T], sub[T:]
            mask = in_region(now, region) & np.all(np.isfinite(later), axis=-1)
            frame_idx, cell_idx = np.nonzero(mask)
            if len(frame_idx) > max_points:
                keep = rng.choice(len(frame_idx), max_points, replace=False)
                frame_idx, cell_idx = frame_idx[keep], cell_idx[keep]
            delta = later[frame_idx, cell_idx] - now[frame_idx, cell_idx]
            acts = action[frame_idx]
            for a, name in enumerate(ACTION_NAMES):
                sel = acts == a
                if sel.any():
                    ax.scatter(
                        delta[sel, 0],
                        delta[sel, 1],
                        s=7,
                        c=ACTION_COLORS[a],
                        marker=ACTION_MARKERS[a],
                        alpha=0.5,
                        lw=0,
                        label=name,
                        rasterized=True,
                    )
            if (acts < 0).any():
                ax.scatter(
                    *delta[acts < 0].T,
                    s=5,
                    c=CONTINUOUS_COLOR,
                    lw=0,
                    label="continuous",
                    rasterized=True,
                )
            ax.axhline(0, c="k", lw=0.5)
            ax.axvline(0, c="k", lw=0.5)
            ax.grid(alpha=0.3)
            _flow_limits(ax, delta)
            if i == 0:
                ax.set_title(f"T = {T} frame{'s' if T > 1 else ''}")
            if j == 0:
                ax.set_ylabel(f"R{i + 1}: Δv (px/frame)")
            if i == len(regions) - 1:
                ax.set_xlabel("Δu (px/frame)")
            ax.text(0.02, 0.02, f"n={int(mask.sum())}", transform=ax.transAxes, fontsize=7)
    handles = [
        axes[0, 0].scatter([], [], c=ACTION_COLORS[a], marker=ACTION_MARKERS[a], label=name)
        for a, name in enumerate(ACTION_NAMES)
    ]
    fig.tight_layout(rect=(0, 0.16 / len(regions), 1, 1))
    fig.legend(
        handles=handles,
        loc="lower center",
        ncol=len(ACTION_NAMES),
        title="action taken at t (points: change of flow T frames later)",
    )
    return fig


def _action_steps(ax, time: np.ndarray, command_v: np.ndarray, color: str, label: str) -> None:
    ax.step(time, command_v, where="post", color=color, lw=1.6, label=label)


def alignment_figure(
    time: np.ndarray,
    vertical_flow: np.ndarray,
    command_v: np.ndarray,
    delay_frames: int,
    candidates: np.ndarray,
    log_likelihood: np.ndarray,
    *,
    rate_hz: float,
    true_delay_frames: float | None = None,
    paper_log_likelihood: np.ndarray | None = None,
    uncertainty_frames: float | None = None,
    verdict: str = "",
) -> Figure:
    """Paper figure 3: the action's effect on the flow, unaligned and aligned, and the likelihood.

    Parameters
    ----------
    time : ndarray (n,)
        Seconds, for a short excerpt of the run.
    vertical_flow : ndarray (n,)
        Mean vertical flow of the floor cells (px/frame).
    command_v : ndarray (n,)
        Commanded forward speed (m/s) over the same frames.
    delay_frames : int
        Estimated delay; the aligned steps are the commands shifted by it.
    candidates, log_likelihood : ndarray (k,)
        Candidate delays (frames) and the estimator's log-likelihood of each.
    rate_hz : float
        Frame rate, for the seconds axis.
    true_delay_frames : float, optional
        The simulator's actuation delay, marked when known.
    paper_log_likelihood : ndarray (k,), optional
        The paper's criterion (draw_delay_curves).
    uncertainty_frames : float, optional
        Spread of the estimate, drawn as a band around it.
    verdict : str
        DelayEstimate.verdict(), the panel's title.
    """
    time = np.asarray(time, float)
    fig = Figure(figsize=(11, 6.8))
    ax_flow, ax_ll = fig.subplots(2, 1, gridspec_kw={"height_ratios": [1.3, 1]})
    ax_flow.plot(time, vertical_flow, c="k", lw=1.2, label="vertical flow, floor cells")
    ax_flow.set_ylabel("vertical flow (px/frame)")
    ax_flow.set_xlabel("time (s)")
    ax_cmd = ax_flow.twinx()
    shifted = np.full_like(np.asarray(command_v, float), np.nan)
    d = int(delay_frames)
    shifted[d:] = np.asarray(command_v, float)[: len(command_v) - d] if d > 0 else command_v
    _action_steps(ax_cmd, time, command_v, "#d62728", "commanded v (unaligned)")
    _action_steps(ax_cmd, time, shifted, "#2ca02c", f"commanded v shifted by {d} frames (aligned)")
    ax_cmd.set_ylabel("commanded forward speed (m/s)")
    # Same zero on both axes, so "no command" and "no flow" sit on one line, and both
    # ranges extended until every command and every flow value is in view.
    lo, hi = ax_flow.get_ylim()
    cmd = np.asarray(command_v, float)
    peak_cmd = float(np.nanmax(np.abs(cmd))) if np.any(cmd != 0) else 1.0
    k = max(abs(lo), abs(hi), 1e-9) / peak_cmd  # flow units per m/s
    lo, hi = min(lo, float(np.nanmin(cmd)) * k * 1.05), max(hi, float(np.nanmax(cmd)) * k * 1.05)
    ax_flow.set_ylim(lo, hi)
    ax_cmd.set_ylim(lo / k, hi / k)
    lines = ax_flow.get_legend_handles_labels()
    cmd_lines = ax_cmd.get_legend_handles_labels()
    ax_flow.legend(
        lines[0] + cmd_lines[0],
        lines[1] + cmd_lines[1],
        loc="upper center",
        bbox_to_anchor=(0.5, -0.14),
        ncol=3,
        fontsize=8,
        frameon=False,
    )
    ax_flow.set_title("Action and its visible effect")
    ax_flow.grid(alpha=0.3)
    draw_delay_curves(
        ax_ll,
        candidates,
        log_likelihood,
        paper_log_likelihood,
        d,
        rate_hz=rate_hz,
        true_delay_frames=true_delay_frames,
        uncertainty_frames=uncertainty_frames,
        verdict=verdict,
    )
    fig.tight_layout()
    return fig


def draw_delay_curves(
    ax,
    candidates: np.ndarray,
    log_likelihood: np.ndarray,
    paper_log_likelihood: np.ndarray | None,
    best_frames: int,
    *,
    rate_hz: float,
    true_delay_frames: float | None = None,
    uncertainty_frames: float | None = None,
    verdict: str = "",
) -> None:
    """The delay likelihood panel: the estimator's curve, the paper's on a second axis (each
    relative to its maximum), the estimate with its uncertainty band, and the truth."""
    candidates = np.asarray(candidates)
    robust = np.asarray(log_likelihood, float)
    ax.plot(
        candidates, robust - np.nanmax(robust), "o-", c=WITH_COLOR, label="robust (the estimate)"
    )
    ax.set_ylabel("robust log-likelihood - max (nats)", color=WITH_COLOR)
    handles, labels = ax.get_legend_handles_labels()
    if paper_log_likelihood is not None:
        paper = np.asarray(paper_log_likelihood, float)
        ax_paper = ax.twinx()
        ax_paper.plot(
            candidates,
            paper - np.nanmax(paper),
            "s--",
            c="#7f7f7f",
            ms=4,
            label="the paper's (incremental mixture)",
        )
        ax_paper.set_ylabel("the paper's log-likelihood - max (nats)", color="#7f7f7f")
        h, lab = ax_paper.get_legend_handles_labels()
        handles, labels = handles + h, labels + lab
    d = int(best_frames)
    line = ax.axvline(d, c="#2ca02c", lw=2, ls="-")
    handles.append(line)
    labels.append(f"estimated: {d} frames")
    u = np.nan if uncertainty_frames is None else float(uncertainty_frames)
    if np.isfinite(u) and u > 0:
        handles.append(ax.axvspan(d - u, d + u, color="#2ca02c", alpha=0.15))
        labels.append(f"uncertainty: +/- {u:.2g} frames")
    if true_delay_frames is not None:
        true = ax.axvline(true_delay_frames, c="k", lw=1.5, ls="--")
        handles.append(true)
        labels.append(f"true actuation delay: {true_delay_frames:g} frames")
    ax.set_xlabel(f"candidate delay (frames at {rate_hz:g} Hz)")
    secax = ax.secondary_xaxis("top", functions=(lambda f: f / rate_hz, lambda s: s * rate_hz))
    secax.set_xlabel("delay (s)")
    ax.legend(handles, labels, fontsize=8, loc="lower right")
    ax.grid(alpha=0.3)
    if verdict:
        ax.set_title(f"Delay estimate {verdict}", fontsize=9)


def _sweep_axes(
    ax,
    sweep: Mapping[str, Mapping[str, Sequence[float]]],
    key: str,
    ls: str = "-",
    suffix: str = "",
) -> None:
    styles = {
        "with_action": (WITH_COLOR, "o", "with action", 1.0),
        "without_action": (WITHOUT_COLOR, "s", "without action", 1.0),
        "paper_with_action": (WITH_COLOR, "^", "paper's configuration, with action", 0.55),
        "paper_without_action": (WITHOUT_COLOR, "v", "paper's configuration, without action", 0.55),
    }
    paper = any(name.startswith("paper_") for name in sweep)
    for name, (color, marker, label, alpha) in styles.items():
        if name not in sweep or key not in sweep[name]:
            continue
        n = np.asarray(sweep[name]["n_components"], float)
        y = np.asarray(sweep[name][key], float)
        if not np.isfinite(y).any():  # e.g. medians absent from an older run's results
            continue
        if paper and not name.startswith("paper_"):
            label = "default, " + label
        order = np.argsort(n)
        line = "--" if name.startswith("paper_") and ls == "-" else ls
        ax.plot(
            n[order], y[order], marker=marker, c=color, ls=line, alpha=alpha, label=label + suffix
        )
    ax.set_xscale("log")
    # Plain numbers (20, 50, 100) rather than powers of ten on the log axis.
    ax.xaxis.set_major_formatter(ScalarFormatter())
    ax.xaxis.set_minor_formatter(ScalarFormatter())
    ax.tick_params(axis="x", which="minor", labelsize=7)
    ax.set_xlabel("number of mixture components")
    ax.grid(alpha=0.3, which="both")
    ax.legend()


def reduction_vs_components_figure(sweep: Mapping[str, Mapping[str, Sequence[float]]]) -> Figure:
    """Paper figure 4: relative AEPE reduction 1 - AEPE/AEPE_naive against model size.

    Parameters
    ----------
    sweep : mapping
        ``{"with_action": {"n_components": [...], "relative_reduction": [...]},
        "without_action": {...}}`` on held-out frames; "paper_with_action" and
        "paper_without_action" (the paper's configuration) are drawn dashed beside them.
    """
    fig = Figure(figsize=(7, 4.2))
    ax = fig.subplots()
    _sweep_axes(ax, sweep, "relative_reduction")
    ax.axhline(0, c=NAIVE_COLOR, lw=1, ls="--")
    ax.axhline(0.5, c="k", lw=0.8, ls=":", label="paper: about half")
    ax.set_ylabel("relative AEPE reduction vs naive")
    ax.set_title("Prediction error reduction on held-out frames")
    ax.legend()
    return fig


def likelihood_ratio_figure(sweep: Mapping[str, Mapping[str, Sequence[float]]]) -> Figure:
    """Paper figure 5: log-likelihood ratio (mean, and median) against the naive predictor,
    by model size.

    Parameters
    ----------
    sweep : mapping
        As for :func:`reduction_vs_components_figure`, with key ``"log_likelihood_ratio"``
        (nats per frame; > 0 favours the model) and optionally
        ``"median_log_likelihood_ratio"``, drawn dotted.
    """
    fig = Figure(figsize=(7, 4.2))
    ax = fig.subplots()
    _sweep_axes(ax, sweep, "log_likelihood_ratio", suffix=" (mean)")
    _sweep_axes(ax, sweep, "median_log_likelihood_ratio", ls=":", suffix=" (median)")
    ax.axhline(0, c=NAIVE_COLOR, lw=1, ls="--", label="naive predictor")
    ax.set_ylabel("log-likelihood ratio vs naive (nats/frame)")
    ax.set_title("Predictive density against the naive predictor, held-out frames")
    ax.legend()
    return fig


def action_segments(ax, time: np.ndarray, action: np.ndarray) -> None:
    """Coloured horizontal bars, one per run of equal action, on ``ax``."""
    time = np.asarray(time, float)
    action = np.asarray(action)
    if len(time) == 0:
        return
    dt = np.median(np.diff(time)) if len(time) > 1 else 1.0
    change = np.flatnonzero(np.diff(action)) + 1
    starts = np.concatenate([[0], change])
    stops = np.concatenate([change, [len(action)]])
    for s, e in zip(starts, stops, strict=True):
        a = int(action[s])
        color = ACTION_COLORS[a] if a >= 0 else CONTINUOUS_COLOR
        ax.broken_barh([(time[s], time[e - 1] - time[s] + dt)], (0, 1), color=color)
    ax.set_yticks([])
    handles = [Rectangle((0, 0), 1, 1, color=c) for c in ACTION_COLORS]
    ax.legend(
        handles,
        ACTION_NAMES,
        ncol=5,
        fontsize=7,
        loc="lower center",
        bbox_to_anchor=(0.5, 1.0),
        frameon=False,
    )


def collision_figure(
    time: np.ndarray,
    signal: np.ndarray,
    bump_times: np.ndarray,
    observed_v: np.ndarray,
    predicted_v: np.ndarray,
    action: np.ndarray,
    *,
    threshold: float | None = None,
    horizon_frames: int | None = None,
    signal_td: np.ndarray | None = None,
    signal_looming: np.ndarray | None = None,
    signal_ttc: np.ndarray | None = None,
    threshold_of: str = "credit",
) -> Figure:
    """Paper figure 6: collision signal with bump events, observed and predicted flow, actions.

    Parameters
    ----------
    time : ndarray (n,)
        Seconds.
    signal : ndarray (n,)
        Collision signal in [0, 1] (credit assignment).
    bump_times : ndarray
        Times of bump onsets (s).
    observed_v, predicted_v : ndarray (n,)
        Mean vertical flow of the floor cells, observed and predicted for that frame.
    action : ndarray (n,)
        Action per frame.
    threshold : float, optional
        Alarm threshold, drawn as a line.
    horizon_frames : int, optional
        Horizon of the predictions, for the legend.
    signal_td : ndarray (n,), optional
        The TD(lambda) value, drawn as a second line.
    signal_looming : ndarray (n,), optional
        The looming anticipator's signal, drawn as a third line.
    signal_ttc : ndarray (n,), optional
        The time-to-contact anticipator's signal, drawn as a fourth line.
    threshold_of : str
        Which anticipator the threshold belongs to (named in the legend).
    """
    time = np.asarray(time, float)
    fig = Figure(figsize=(12, 6.5))
    ax_sig, ax_flow, ax_act = fig.subplots(
        3, 1, sharex=True, gridspec_kw={"height_ratios": [1.3, 1.3, 0.35]}
    )
    ax_sig.plot(time, signal, c="#9467bd", lw=1.3, label="collision signal (credit)")
    if signal_td is not None:
        ax_sig.plot(time, signal_td, c="#8c564b", lw=1.0, alpha=0.8, label="TD(λ) value")
    if signal_looming is not None:
        ax_sig.plot(time, signal_looming, c="#ff7f0e", lw=1.5, label="looming (now + forecast)")
    if signal_ttc is not None:
        ax_sig.plot(time, signal_ttc, c="#2ca02c", lw=1.2, label="time to contact (ttc)")
    for i, tb in enumerate(np.asarray(bump_times, float)):
        ax_sig.axvline(tb, c="#d62728", lw=1.5, label="bump" if i == 0 else None)
    if threshold is not None:
        ax_sig.axhline(
            threshold,
            c="k",
            ls=":",
            lw=1,
            label=f"alarm threshold {threshold:.2f} ({threshold_of})",
        )
    ax_sig.set_ylim(-0.02, 1.02)
    ax_sig.set_ylabel("signal")
    ax_sig.legend(loc="upper left", fontsize=8, ncol=4)
    ax_sig.grid(alpha=0.3)
    ax_sig.set_title("Collision anticipation on the held-out run")
    label = "predicted" + (f" (T = {horizon_frames} frames ahead)" if horizon_frames else "")
    ax_flow.plot(time, observed_v, c="k", lw=1.1, label="observed")
    ax_flow.plot(time, predicted_v, c=WITH_COLOR, lw=1.1, alpha=0.85, label=label)
    ax_flow.set_ylabel("vertical flow,\nfloor cells (px/frame)")
    ax_flow.legend(loc="upper left", fontsize=8)
    ax_flow.grid(alpha=0.3)
    action_segments(ax_act, time, action)
    ax_act.set_xlabel("time (s)")
    fig.tight_layout()
    return fig


def frames_with_flow_figure(
    images: Sequence[np.ndarray],
    observed: np.ndarray,
    predicted: np.ndarray,
    titles: Sequence[str],
    *,
    arrow_scale: float | None = None,
    ncols: int = 3,
) -> Figure:
    """Camera frames with the observed (white) and predicted (cyan) grid flow as arrows.

    Parameters
    ----------
    images : sequence of (H, W, 3) uint8
    observed, predicted : ndarray (k, rows, cols, 2)
        Grid flow in px/frame for each image.
    titles : sequence of str
    arrow_scale : float, optional
        Arrows are drawn ``arrow_scale`` times their length; by default the power of two
        that makes the 75th-percentile observed vector about 45% of a cell wide.
    """
    k = len(images)
    grid = observed.shape[1:3]
    if arrow_scale is None:
        arrow_scale = auto_arrow_scale(observed, images[0].shape[1] / grid[1])
    ncols = min(ncols, k)
    nrows = int(np.ceil(k / ncols))
    fig = Figure(figsize=(4.2 * ncols, 3.4 * nrows + 0.4))
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel()
    for ax in axes[k:]:
        ax.set_axis_off()
    for i in range(k):
        ax = axes[i]
        img = images[i]
        ax.imshow(img)
        x, y = np.meshgrid(*Grid.of(grid).cell_centres(img.shape[1], img.shape[0]))
        # Observed drawn wide and predicted narrow on top, so both stay visible when they agree.
        for field, color, label, width in (
            (observed[i], "white", "observed", 0.012),
            (predicted[i], "cyan", "predicted", 0.005),
        ):
            ok = np.all(np.isfinite(field), axis=-1)
            ax.quiver(
                x[ok],
                y[ok],
                field[..., 0][ok] * arrow_scale,
                field[..., 1][ok] * arrow_scale,
                color=color,
                angles="xy",
                scale_units="xy",
                scale=1,
                width=width,
                label=label,
                edgecolor="k",
                linewidth=0.4,
            )
        ax.plot(x.ravel(), y.ravel(), "k.", ms=3)
        ax.set_title(titles[i], fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    axes[0].legend(loc="lower left", fontsize=7, framealpha=0.8)
    fig.suptitle(
        f"Observed (white) and predicted (cyan) grid flow, arrows x{arrow_scale:g}", fontsize=10
    )
    fig.tight_layout()
    return fig


def auto_arrow_scale(flow: np.ndarray, cell_width: float) -> float:
    """A power-of-two magnification drawing the 75th-percentile vector ~0.45 cell wide."""
    mag = np.linalg.norm(np.asarray(flow, float), axis=-1)
    mag = mag[np.isfinite(mag)]
    typical = float(np.percentile(mag, 75)) if mag.size else 0.0
    if typical <= 0:
        return 1.0
    return float(2.0 ** np.floor(np.log2(max(0.45 * cell_width / typical, 2**-4))))


def learning_curve_figure(curves: Mapping[str, Mapping[str, Sequence[float]]]) -> Figure:
    """Relative AEPE reduction on held-out frames against minutes of learning.

    Parameters
    ----------
    curves : mapping
        ``{"with_action": {"minutes": [...], "relative_reduction": [...]},
        "without_action": {...}}``.
    """
    fig = Figure(figsize=(7, 4.2))
    ax = fig.subplots()
    styles = {
        "with_action": (WITH_COLOR, "o", "with action"),
        "without_action": (WITHOUT_COLOR, "s", "without action"),
    }
    for name, (color, marker, label) in styles.items():
        if name in curves:
            ax.plot(
                curves[name]["minutes"],
                curves[name]["relative_reduction"],
                marker=marker,
                c=color,
                label=label,
            )
    ax.axhline(0, c=NAIVE_COLOR, lw=1, ls="--", label="naive predictor")
    ax.set_xlabel("minutes of experience learnt")
    ax.set_ylabel("relative AEPE reduction vs naive")
    ax.set_title("Learning curve (held-out frames)")
    ax.grid(alpha=0.3)
    ax.legend()
    return fig


def path_figure(xy: np.ndarray, bump_index: np.ndarray, *, title: str = "") -> Figure:
    """Top-down path (e.g. integrated from wheel odometry) with bumps marked.

    Used where the room layout is unknown (imported recordings); simulated runs use the
    simulator's own map with the furniture drawn.
    """
    xy = np.asarray(xy, float)
    fig = Figure(figsize=(6, 6))
    ax = fig.subplots()
    ax.plot(xy[:, 0], xy[:, 1], c="#1f77b4", lw=1)
    ax.plot(*xy[0], "go", label="start")
    idx = np.asarray(bump_index, int)
    if idx.size:
        ax.plot(xy[idx, 0], xy[idx, 1], "rx", ms=9, mew=2, label="bump")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or "Path from wheel odometry")
    ax.grid(alpha=0.3)
    ax.legend()
    return fig


def integrate_odometry(velocity: np.ndarray, rate_hz: float) -> np.ndarray:
    """Planar path (N, 2) from (v, w) wheel velocities by unicycle dead reckoning.

    Each step moves along the heading at its middle (second order: exact chords on arcs up
    to the tiny difference between arc and chord length).
    """
    velocity = np.nan_to_num(np.asarray(velocity, float))
    dt = 1.0 / rate_hz
    yaw = np.concatenate([[0.0], np.cumsum(velocity[:-1, 1] * dt)]) + 0.5 * velocity[:, 1] * dt
    step = velocity[:, 0] * dt
    xy = np.stack([np.cumsum(step * np.cos(yaw)), np.cumsum(step * np.sin(yaw))], axis=1)
    return np.vstack([[0.0, 0.0], xy[:-1]])


def busiest_window(events: np.ndarray, width: int) -> slice:
    """The ``width``-frame window holding the most events (the whole run if shorter)."""
    events = np.asarray(events, int)
    if len(events) <= width:
        return slice(0, len(events))
    counts = np.convolve(events, np.ones(width, int), mode="valid")
    start = int(np.argmax(counts))
    return slice(start, start + width)
