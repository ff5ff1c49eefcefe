"""The guard: bumps, distance and false stops with and without it, on the same worlds.

Each world runs twice from the same start with the same driver (``flowahead live --fast``,
everything learnt online from the first frame): once without the guard, once with it.
Prints JSON: per run the live summary, and over the worlds the totals, bumps per minute,
distance, false stops per minute and the ratios (guard / no guard). World seeds default
to 100, 101, 102: seeds 0-49 are for tuning, these are never tuned on. Runs go to a pool
of ``--workers`` processes.

Run ``python benchmarks/bench_guard.py [--quick] [--worlds 100,101,102] [--minutes 10]
[--workers 1] [--out guard.json] [--figure guard.png] [--reuse-unguarded earlier.json]``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("FLOWAHEAD_NO_PROGRESS", "1")


def one_run(world: int, minutes: float, guard: bool) -> dict:
    from flowahead.live import LiveSettings
    from flowahead.live.comparison import one_run as live_run

    run = live_run(LiveSettings(world_seed=world, minutes=minutes, guard=guard))
    print(
        f"world {world} guard {'on' if guard else 'off'}: {run['bumps']} bumps, "
        f"{run['distance_m']:.0f} m, {run['stops']} stops ({run['wall_s']:.0f} s)",
        file=sys.stderr,
        flush=True,
    )
    return run


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one world, 1 minute")
    parser.add_argument("--worlds", default="100,101,102")
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    parser.add_argument("--figure", type=Path, default=None, help="draw the figure (PNG)")
    parser.add_argument(
        "--reuse-unguarded",
        type=Path,
        default=None,
        help="take the no-guard runs from an earlier benchmark JSON of the same worlds and "
        "minutes (driving without the guard does not depend on its settings)",
    )
    args = parser.parse_args(argv)
    worlds = [int(w) for w in args.worlds.split(",")]
    minutes = args.minutes
    if args.quick:
        worlds, minutes = worlds[:1], 1.0
    reused = []
    if args.reuse_unguarded is not None:
        saved = json.loads(args.reuse_unguarded.read_text())
        saved_runs = saved.get("runs", [])
        reused = [
            r
            for r in saved_runs
            if not r["guard"] and r["world_seed"] in worlds and r["minutes"] == minutes
        ]
    have = {r["world_seed"] for r in reused}
    jobs = [(w, minutes, g) for w in worlds for g in (False, True) if g or w not in have]
    start = time.perf_counter()
    runs: list[dict] = list(reused)
    with ProcessPoolExecutor(max(1, args.workers)) as pool:
        for run in as_completed([pool.submit(one_run, *job) for job in jobs]):
            runs.append(run.result())
            if args.out is not None:  # what has finished so far, should the rest not
                from flowahead.files import write_json

                write_json(args.out.with_suffix(".partial.json"), {"runs": runs})
    from flowahead.evaluation.guard_comparison import summarise_guard

    runs.sort(key=lambda r: (r["world_seed"], r["guard"]))
    result = {
        "worlds": worlds,
        "minutes_per_run": minutes,
        "workers": args.workers,
        "reused_unguarded_from": str(args.reuse_unguarded) if reused else None,
        "cpus": os.cpu_count(),
        "runs": runs,
        "summary": summarise_guard(runs),
        "wall_s": time.perf_counter() - start,
        "command": " ".join(
            [Path(sys.argv[0]).name, *(argv if argv is not None else sys.argv[1:])]
        ),
    }
    from flowahead.files import write_json

    if args.out is not None:
        write_json(args.out, result)
    if args.figure is not None:
        from flowahead.evaluation.guard_comparison import save_guard_figure

        save_guard_figure(result, args.figure)
    print(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    main()
