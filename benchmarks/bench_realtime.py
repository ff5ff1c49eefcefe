"""Real-time cost of live anticipation: FlowForecaster.step plus the collision signal.

Prints JSON: per-step milliseconds (mean, median, p99) of step() + every collision
anticipator's update() (credit, td, looming, ttc, as flowahead.live.Session calls them) at
the default 4 x 5 grid and at 8 x 6, on one core,
and the flatness over a long stream (mean ms and component count per block of minutes:
bounded by pruning and the component cap, so the cost must not grow).

The stream is synthetic (no rendering, so only the learner is timed): the five actions
held for 1-3 s, wheel velocity following the command 6 frames late, grid flow = velocity
times fixed per-cell patterns whose depth-like gain drifts slowly (the scene changes, so
novel situations keep appearing), plus noise, and a bump when the gain peaks.

    python benchmarks/bench_realtime.py            # 60 min at 4x5, 10 min at 8x6
    python benchmarks/bench_realtime.py --quick    # 5 min each
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # one core, as on the robot

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from flowahead.anticipation.anticipator import (  # noqa: E402
    ANTICIPATOR_NAMES,
    StreamSpec,
    make_anticipator,
)
from flowahead.anticipation.forecaster import FlowForecaster  # noqa: E402
from flowahead.grid import Grid  # noqa: E402
from flowahead.io.actions import ACTION_COMMANDS  # noqa: E402

RATE = 15.0


def synthetic_stream(minutes: float, grid: tuple[int, int], seed: int = 0):
    """(flow, action, velocity, bump) arrays of a synthetic drive (module docstring)."""
    rng = np.random.default_rng(seed)
    n = int(minutes * 60 * RATE)
    holds = []
    while sum(len(h) for h in holds) < n:
        holds.append(np.full(rng.integers(15, 45), rng.integers(0, 5)))
    action = np.concatenate(holds)[:n]
    vel = np.zeros((n, 2))
    vel[6:] = ACTION_COMMANDS[action[:-6]]
    pattern = rng.normal(size=(2, *grid, 2))
    t = np.arange(n) / RATE
    gain = 1.0 + 0.6 * np.sin(2 * np.pi * t / 47.0) + 0.3 * np.sin(2 * np.pi * t / 613.0)
    flow = np.einsum("nk,kijc->nijc", vel / [0.3, 0.6], pattern) * gain[:, None, None, None]
    flow += 0.05 * rng.normal(size=flow.shape)
    bump = gain > 1.75
    return flow.astype(np.float32), action, vel.astype(np.float32), bump


def time_stream(minutes: float, grid: tuple[int, int], block_minutes: float) -> dict:
    """Run the live loop along a synthetic stream; per-step timings and flatness."""
    flow, action, vel, bump = synthetic_stream(minutes, grid)
    fc = FlowForecaster(7, grid=grid)
    spec = StreamSpec.of(RATE, Grid(*grid), 320, 240)
    signals = [make_anticipator(name, spec) for name in ANTICIPATOR_NAMES]
    n = flow.shape[0]
    ms = np.empty(n)
    components = np.empty(n, dtype=np.int64)
    for i in range(n):
        start = time.perf_counter()
        f = fc.step(flow[i], int(action[i]), vel[i])
        for a in signals:
            a.update(flow[i], int(action[i]), vel[i], bool(bump[i]), f)
        ms[i] = 1000.0 * (time.perf_counter() - start)
        components[i] = fc.n_components
    live = ms[fc.warmup + fc.horizon :]  # after the warm-up (which is free)
    block = int(block_minutes * 60 * RATE)
    blocks = [
        {
            "minute_end": round((b + block) / RATE / 60.0, 2),
            "mean_ms": float(ms[b : b + block].mean()),
            "p99_ms": float(np.percentile(ms[b : b + block], 99)),
            "components": int(components[min(b + block, n) - 1]),
        }
        for b in range(0, n - block + 1, block)
    ]
    first, last = blocks[0]["mean_ms"], blocks[-1]["mean_ms"]
    return {
        "grid": list(grid),
        "minutes": minutes,
        "steps": n,
        "mean_ms": float(live.mean()),
        "median_ms": float(np.median(live)),
        "p99_ms": float(np.percentile(live, 99)),
        "max_components": int(components.max()),
        "final_components": int(components[-1]),
        "last_over_first_block_ms": float(last / first) if first > 0 else None,
        "within_5ms_target": bool(np.median(live) <= 5.0),
        "blocks": blocks,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="5-minute streams")
    args = parser.parse_args()
    long_minutes, wide_minutes = (5.0, 5.0) if args.quick else (60.0, 10.0)
    out = {
        "benchmark": "realtime",
        "quick": args.quick,
        "default_grid": time_stream(long_minutes, (4, 5), block_minutes=1.0 if args.quick else 5.0),
        "grid_8x6": time_stream(wide_minutes, (6, 8), block_minutes=1.0),
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
