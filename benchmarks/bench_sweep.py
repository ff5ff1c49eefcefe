"""Sweep engine: wall time of the same cells on 1 and 2 local workers, and its overhead.

The cells are pipeline runs on synthetic Recordings (flowahead.evaluation.example_data, no
simulation), each with its own seed, so that the cells cost the same and nothing else runs
beside them. Each sweep starts from an empty folder (its LocalCluster's start included);
``overhead_per_cell_s`` is the 1-worker sweep's wall time beyond the sum of the pipeline
runs' own wall times (``RunResult.wall_s``) and the start and close of a 1-worker
LocalCluster (``cluster_start_and_close_s``), divided by the cells: the worker's first
import of flowahead, task transfer, the cell folder's rename, results.parquet, summary.json
and the report.
``resume_s`` is the same sweep again, every cell finished (nothing runs, no cluster).

Usage: python benchmarks/bench_sweep.py [--cells 4] [--frames 1800]   (prints JSON)
Run it alone: it competes for the cores with anything else running.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import tempfile
import time
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cells", type=int, default=4, help="Cells per sweep.")
    parser.add_argument("--frames", type=int, default=1800, help="Frames per Recording.")
    args = parser.parse_args()
    os.environ.setdefault("FLOWAHEAD_NO_PROGRESS", "1")

    from flowahead.evaluation.example_data import example_recording
    from flowahead.evaluation.settings import RunSettings
    from flowahead.evaluation.sweep import run_sweep

    root = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    try:
        recs = [
            example_recording(root / f"robot{i}.h5", n=args.frames, seed=i)
            for i in range(args.cells)
        ]
        base = RunSettings(
            minutes=2, test_minutes=1, max_delay_s=0.6, sweep_initial_std=(), baselines=False
        )
        from flowahead.evaluation.sweep import dask_client

        start = time.perf_counter()
        with dask_client(workers=1):
            pass
        cluster_s = time.perf_counter() - start
        walls, pipeline = {}, {}
        for workers in (1, 2):
            out = root / f"sweep{workers}"
            start = time.perf_counter()
            result = run_sweep(out, base=base, recordings=recs, workers=workers)
            walls[workers] = time.perf_counter() - start
            assert not result.failed, result.failed
            pipeline[workers] = sum(r["pipeline_wall_s"] for r in result.records)
        start = time.perf_counter()
        again = run_sweep(root / "sweep1", base=base, recordings=recs, workers=1)
        resume = time.perf_counter() - start
        assert again.reused == args.cells
        report = {
            "cells": args.cells,
            "frames_per_recording": args.frames,
            "cpu_count": os.cpu_count(),
            "wall_s": {"1_worker": round(walls[1], 2), "2_workers": round(walls[2], 2)},
            "speedup_2_over_1": round(walls[1] / walls[2], 2),
            "pipeline_s_sum": {
                "1_worker": round(pipeline[1], 2),
                "2_workers": round(pipeline[2], 2),
            },
            "cluster_start_and_close_s": round(cluster_s, 2),
            "overhead_per_cell_s": round((walls[1] - pipeline[1] - cluster_s) / args.cells, 2),
            "resume_s": round(resume, 2),
        }
        print(json.dumps(report, indent=1))
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
