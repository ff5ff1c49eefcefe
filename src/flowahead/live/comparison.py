"""Guard against no guard: the same worlds driven twice, with the learner in the loop.

Each world runs from the same start with the same driver (:func:`~flowahead.live.run_live`,
as fast as it computes, everything learnt online from the first frame), once without the
guard and once with it; the runs go to ``jobs`` processes (:func:`flowahead.parallel.
parallel_map`). ``flowahead demo`` draws the result in its report and
benchmarks/bench_guard.py measures it over several worlds; the summary and the figure are
:mod:`flowahead.evaluation.guard_comparison`'s.
"""

from __future__ import annotations

import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

from flowahead.evaluation.guard_comparison import GUARD_JSON, summarise_guard
from flowahead.live.robot import LiveSettings, run_live
from flowahead.parallel import parallel_map


def one_run(settings: LiveSettings) -> dict[str, Any]:
    """One live run's summary as JSON values, with its wall time (``wall_s``)."""
    start = time.perf_counter()
    summary = run_live(replace(settings, realtime=False), progress=False)
    return {**summary.to_dict(), "wall_s": time.perf_counter() - start}


def compare_guard(
    base: LiveSettings,
    worlds: list[int] | None = None,
    *,
    jobs: int | None = None,
    label: str | None = "guard vs no guard",
) -> dict[str, Any]:
    """Drive every world of ``worlds`` (default: ``base``'s) without and with the guard.

    Returns
    -------
    dict
        ``settings`` (``base`` as JSON values), ``runs`` (one live summary per world and
        condition, sorted by world, unguarded first) and ``summary``
        (:func:`~flowahead.evaluation.guard_comparison.summarise_guard`).

    Examples
    --------
    >>> s = LiveSettings(minutes=0.05, width=64, height=48)
    >>> result = compare_guard(s, jobs=1, label=None)
    >>> [(r["world_seed"], r["guard"]) for r in result["runs"]]
    [(0, False), (0, True)]
    >>> result["summary"]["no_guard"]["minutes"]
    0.05
    """
    worlds = [base.world_seed] if worlds is None else [int(w) for w in worlds]
    todo = [replace(base, world_seed=w, guard=g) for w in worlds for g in (False, True)]
    runs = parallel_map(one_run, todo, jobs=jobs, label=label)
    runs.sort(key=lambda r: (r["world_seed"], r["guard"]))
    return {"settings": asdict(base), "runs": runs, "summary": summarise_guard(runs)}


def guard_for_run(run_dir: str | Path, result: Any, minutes: float, *, jobs: int | None = None):
    """:func:`compare_guard` on a simulated run's own world and robot, into the run folder.

    The world seed, rate, image size and actuation delay are the run's; the horizon is
    its T. The comparison is a stage of the run's cache (reused when the same run asks
    again) and is copied to ``run_dir/guard.json``. Returns that path, or None for a
    Recording (no simulator to drive) or ``minutes`` 0.
    """
    from flowahead.evaluation.cache import StageCache, code_version
    from flowahead.files import read_json, write_json

    if not result.settings.simulated or minutes <= 0:
        return None
    run_dir = Path(run_dir)
    world = result.settings.source
    base = LiveSettings(
        world_seed=world.world_seed,
        minutes=float(minutes),
        realtime=False,
        horizon=int(result.horizon_frames),
        width=world.width,
        height=world.height,
        rate_hz=world.rate_hz,
        actuation_delay_s=world.actuation_delay_s,
    )
    params = {
        "live": asdict(base),
        "v": code_version("live", "sim", "vision", "anticipation", "mixture", "io", "evaluation"),
    }

    def build(folder: Path) -> None:
        write_json(folder / GUARD_JSON, compare_guard(base, jobs=jobs))

    stage = StageCache(run_dir / "cache").run("guard", params, build)
    return write_json(run_dir / GUARD_JSON, read_json(stage.file(GUARD_JSON)))


__all__ = ["compare_guard", "guard_for_run", "one_run"]
