"""Guard against no guard on the same worlds: the summary and the figure.

Pure functions of the runs' live summaries (``flowahead.live.LiveSummary.to_dict()``, one
per world and condition), as benchmarks/bench_guard.py and ``flowahead demo`` write them:
:func:`summarise_guard` totals each condition and gives the guard's ratios against the
goals of issue 14 (at least 70% fewer bumps per minute, at least 70% of the distance kept),
:func:`guard_figure` draws them per world.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from flowahead.errors import DataError

#: The file a run folder holds its guard comparison in (the report draws it as figure 10).
GUARD_JSON = "guard.json"
GOAL_BUMP_REDUCTION = 0.7
GOAL_DISTANCE_KEPT = 0.7
COLOURS = {False: "#8a8a8a", True: "#1f77b4"}
PANELS = (
    ("bumps_per_min", "bumps per minute"),
    ("distance_m", "distance travelled (m)"),
    ("false_stops_per_min", "false stops per minute"),
)


def summarise_guard(runs: list[Mapping[str, Any]]) -> dict[str, Any]:
    """Totals per condition (``no_guard``, ``guard``) and the guard's ratios to no guard.

    Bumps and false stops per minute are totals over the total minutes (pooled over the
    worlds); ``bump_reduction`` is 1 - guarded / unguarded bumps per minute and
    ``distance_kept`` the guarded share of the unguarded distance.

    >>> runs = [{"world_seed": 1, "guard": g, "minutes": 10.0, "bumps": b,
    ...          "distance_m": d, "stops": s, "false_stops": f}
    ...         for g, b, d, s, f in ((False, 20, 100.0, 0, 0), (True, 5, 90.0, 12, 2))]
    >>> s = summarise_guard(runs)
    >>> s["guard"]["bumps_per_min"], s["bump_reduction"], s["distance_kept"]
    (0.5, 0.75, 0.9)
    >>> s["goals"]["bump_reduction_met"], s["goals"]["distance_kept_met"]
    (True, True)
    """
    out: dict[str, Any] = {}
    for name, guard in (("no_guard", False), ("guard", True)):
        rs = [r for r in runs if bool(r["guard"]) is guard]
        minutes = sum(float(r["minutes"]) for r in rs)
        bumps = sum(int(r["bumps"]) for r in rs)
        false_stops = sum(int(r["false_stops"]) for r in rs)
        out[name] = {
            "runs": len(rs),
            "minutes": minutes,
            "bumps": bumps,
            "bumps_per_min": bumps / minutes if minutes else None,
            "distance_m": sum(float(r["distance_m"]) for r in rs),
            "stops": sum(int(r["stops"]) for r in rs),
            "false_stops": false_stops,
            "false_stops_per_min": false_stops / minutes if minutes else None,
        }
    g, n = out["guard"], out["no_guard"]
    reduction = (
        1.0 - g["bumps_per_min"] / n["bumps_per_min"]
        if n["bumps_per_min"] and g["bumps_per_min"] is not None
        else None
    )
    kept = g["distance_m"] / n["distance_m"] if n["distance_m"] and g["runs"] else None
    out["bump_reduction"] = reduction
    out["distance_kept"] = kept
    out["goals"] = {
        "bump_reduction_at_least": GOAL_BUMP_REDUCTION,
        "distance_kept_at_least": GOAL_DISTANCE_KEPT,
        "bump_reduction_met": reduction is not None and reduction >= GOAL_BUMP_REDUCTION,
        "distance_kept_met": kept is not None and kept >= GOAL_DISTANCE_KEPT,
    }
    return out


def guard_table(bench: Mapping[str, Any]) -> dict[str, dict[int, dict[str, float]]]:
    """{"no_guard" | "guard": {world: summary}} from the benchmark's runs.

    >>> runs = [{"world_seed": 100, "guard": g, "bumps_per_min": b, "distance_m": 50.0,
    ...          "false_stops_per_min": 0.0} for g, b in ((False, 2.0), (True, 0.5))]
    >>> guard_table({"runs": runs})["guard"][100]["bumps_per_min"]
    0.5
    """
    runs = bench.get("runs")
    if not runs:
        raise DataError("the guard benchmark JSON has no runs")
    table: dict[str, dict[int, dict[str, float]]] = {"no_guard": {}, "guard": {}}
    for run in runs:
        table["guard" if run["guard"] else "no_guard"][int(run["world_seed"])] = run
    return table


def guard_figure(bench: Mapping[str, Any]):
    """A matplotlib Figure: per world, guard against no guard, for bumps per minute,
    distance and false stops per minute; the overall bump reduction in the title.

    >>> runs = [{"world_seed": w, "guard": g, "bumps_per_min": 2.0 - g, "distance_m": 40.0,
    ...          "false_stops_per_min": 0.1 * g} for w in (100, 101) for g in (False, True)]
    >>> fig = guard_figure({"runs": runs, "summary": {"bump_reduction": 0.5,
    ...                                               "distance_kept": 1.0}})
    >>> [ax.get_title() for ax in fig.axes]
    ['bumps per minute', 'distance travelled (m)', 'false stops per minute']
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    table = guard_table(bench)
    worlds = sorted(set(table["no_guard"]) | set(table["guard"]))
    fig = Figure(figsize=(10, 3.4), dpi=110)
    FigureCanvasAgg(fig)
    x = np.arange(len(worlds))
    for i, (key, title) in enumerate(PANELS):
        ax = fig.add_subplot(1, len(PANELS), i + 1)
        for offset, (name, guard) in ((-0.2, ("no_guard", False)), (0.2, ("guard", True))):
            values = [table[name].get(w, {}).get(key, np.nan) for w in worlds]
            label = "guard" if guard else "no guard"
            ax.bar(x + offset, values, width=0.4, color=COLOURS[guard], label=label)
        top = np.nanmax([table[n].get(w, {}).get(key, np.nan) for n in table for w in worlds])
        ax.set_ylim(0, 1.1 * top if top > 0 else 1.0)  # counts and rates start at 0
        ax.set_xticks(x, [str(w) for w in worlds])
        ax.set_xlabel("world seed")
        ax.set_title(title)
        if i == 0:
            ax.legend(fontsize=8)
    summary = bench.get("summary", {})
    red, kept = summary.get("bump_reduction"), summary.get("distance_kept")
    if red is not None and kept is not None:
        fig.suptitle(
            f"guard: {100 * red:.0f}% fewer bumps per minute, {100 * kept:.0f}% of the distance",
            fontsize=10,
        )
    fig.tight_layout()
    return fig


def save_guard_figure(bench: Mapping[str, Any], out_png: str | Path) -> Path:
    """Draw :func:`guard_figure` to a PNG, atomically."""
    from flowahead.files import atomic_path

    out_png = Path(out_png)
    with atomic_path(out_png) as tmp:
        guard_figure(bench).savefig(tmp, format="png")
    return out_png
