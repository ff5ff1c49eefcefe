"""Flow estimators: speed at 320x240, accuracy on Middlebury and on a simulated run.

Prints one JSON object:
- ``speed``: ms per 320x240 frame pair per estimator (median wall time of repeats on the
  real RubberWhale pair resized to 320x240; also CPU ms, and the machine's load), pairs/s,
  and the targets (DIS fast >= 300 pairs/s, phase >= 10 pairs/s on the CPU);
- ``grid_sampling`` and ``ground_truth``: ms per 320x240 field;
- ``middlebury``: AEPE / AAE / density / endpoint RMSE per estimator on Dimetrodon and
  RubberWhale, with the reference figures they are compared with (``references``);
- ``simulated``: AEPE against the simulator's ground truth, dense and on the 5x4 grid, on
  a short run of the default world (skipped with --no-sim).

Run ``nice python benchmarks/bench_flow.py [--quick] [--sim-seconds S] [--no-sim]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("FLOWAHEAD_NO_PROGRESS", "1")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from flowahead.vision import (  # noqa: E402
    VARIANTS,
    endpoint_errors,
    flow_errors,
    ground_truth_flow,
    make_estimator,
    read_flo,
    sample_grid,
    to_gray,
)
from flowahead.vision.frames import read_frame  # noqa: E402

DATA = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "flow" / "middlebury"
ESTIMATORS = list(VARIANTS.values())
TARGET_PAIRS_PER_S = {"dis-fast": 300.0, "phase": 10.0}

# Published reference figures for RubberWhale: OpenCV's accuracy tests bound the endpoint
# RMSE (px) of each of its classical estimators on this very pair.
OPENCV_RUBBERWHALE_RMSE_BOUNDS = {
    "dis-ultrafast (Kroeger et al. 2016)": 0.86,
    "dis-fast": 0.74,
    "dis-medium": 0.49,
    "variational refinement alone (Brox et al. 2004 energy)": 0.86,
    "SimpleFlow (Tao et al. 2012)": 0.37,
    "DeepFlow (Weinzaepfel et al. 2013)": 0.35,
    "SparseToDense (PyrLK + interpolation)": 0.52,
    "PCAFlow (Wulff & Black 2015)": 0.55,
    "dense RLOF, EPIC / geodesic interpolation (Senst et al.)": [0.44, 0.53],
}
# Published per-pair figures of classical methods on these very pairs (frame10 -> frame11).
# Pinto et al.'s values are read from a course project's table that compares with them
# ("Professor" column; the course brief names the paper), Sun et al.'s from a port of their
# code that reports the MATLAB reference value; neither paper's own table was reachable here.
PINTO_2013 = (
    "A. M. Pinto, A. P. Moreira, M. V. Correia, P. G. Costa, 'Revisiting Lucas-Kanade and "
    "Horn-Schunck', Journal of Computer Engineering and Informatics 1(2):23-29, 2013; values "
    "as tabulated in github.com/XavierVerbrugge2000/VC_Project discussing_results/*.md"
)
SUN_2010 = (
    "D. Sun, S. Roth, M. J. Black, 'Secrets of Optical Flow Estimation and Their Principles', "
    "CVPR 2010: Classic+NL-Fast, MATLAB reference value quoted in "
    "github.com/jordanshivers/optical-flow-python README.md"
)
PUBLISHED = {
    "Dimetrodon": {
        "Lucas-Kanade (multi-channel, multi-resolution, iterative refinement)": {
            "aepe": 0.392,
            "aae": 8.48,
            "source": PINTO_2013,
        },
        "Horn-Schunck (same)": {"aepe": 0.454, "aae": 10.02, "source": PINTO_2013},
    },
    "RubberWhale": {
        "Lucas-Kanade (multi-channel, multi-resolution, iterative refinement)": {
            "aepe": 0.345,
            "aae": 6.87,
            "source": PINTO_2013,
        },
        "Horn-Schunck (same)": {"aepe": 0.432, "aae": 10.70, "source": PINTO_2013},
        "Classic+NL-Fast": {"aae": 2.401, "source": SUN_2010},
    },
}
REFERENCES = {
    "published_per_pair": PUBLISHED,
    "opencv_rubberwhale_epe_rmse_bounds": {
        "source": "OpenCV 4.x modules/video/test/test_OF_accuracy.cpp and opencv_contrib "
        "modules/optflow/test/test_OF_accuracy.cpp (ReferenceAccuracy tests)",
        "metric": "endpoint RMSE upper bound on RubberWhale, px",
        "bounds": OPENCV_RUBBERWHALE_RMSE_BOUNDS,
        "range": [0.35, 0.86],
    },
    "classical_range_measured_here": (
        "AEPE range spanned by OpenCV Farneback (SCIA 2003) and DIS fast/medium (ECCV 2016) "
        "run here on the same pairs"
    ),
    "not_found": "no citable per-pair AEPE below Lucas-Kanade's was found (the tables of "
    "Baker et al. 2011 and Sun et al. 2014 were not reachable), so the published AEPE range "
    "has only an upper end here; no figure is quoted from memory",
    "data": "Baker, Scharstein, Lewis, Roth, Black, Szeliski, 'A Database and Evaluation "
    "Methodology for Optical Flow', IJCV 92(1), 2011",
}


def place_in_range(value: float, bounds: tuple[float, float]) -> str:
    """Where ``value`` (an error: lower is better) lies against the cited figures."""
    low, high = bounds
    if value < low:
        return "better than every cited figure"
    return "within the cited range" if value <= high else "worse than every cited figure"


def published_range(sequence: str, metric: str) -> tuple[float, float]:
    """(lowest, highest) published value of ``metric`` on ``sequence``."""
    values = [m[metric] for m in PUBLISHED[sequence].values() if metric in m]
    return min(values), max(values)


def _median_ms(fn: Callable[[], Any], repeats: int) -> float:
    """Median wall-clock milliseconds of one call."""
    return _timed(fn, repeats)[0]


def _timed(fn: Callable[[], Any], repeats: int) -> tuple[float, float]:
    """Median wall-clock ms of one call, and mean process CPU ms (all threads) per call.

    On a machine shared with other jobs the wall time grows with the load; the CPU time
    measures the work itself.
    """
    fn()  # warm-up (OpenCV allocations, caches)
    times = []
    cpu_start = time.process_time()
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    cpu = (time.process_time() - cpu_start) / repeats
    return 1000.0 * statistics.median(times), 1000.0 * cpu


def _speed_pair() -> tuple[np.ndarray, np.ndarray, str]:
    folder = DATA / "RubberWhale"
    if folder.is_dir():
        frames = [read_frame(folder / f"frame1{i}.png") for i in (0, 1)]
        source = "Middlebury RubberWhale resized to 320x240"
    else:  # no shared data: a smooth random texture moved by (1.5, -0.5) px
        rng = np.random.default_rng(0)
        base = cv2.GaussianBlur(rng.uniform(0, 255, (260, 340)).astype(np.float32), (0, 0), 2)
        shifted = np.roll(base, (1, 1), axis=(0, 1))
        frames = [base[10:250, 10:330], shifted[10:250, 10:330]]
        source = "synthetic texture (shared Middlebury data absent)"
    small = [cv2.resize(f, (320, 240), interpolation=cv2.INTER_AREA) for f in frames]
    return (
        np.clip(small[0], 0, 255).astype(np.uint8),
        np.clip(small[1], 0, 255).astype(np.uint8),
        source,
    )


def bench_speed(repeats: int) -> dict[str, Any]:
    """ms per 320x240 pair for every estimator."""
    first, second, source = _speed_pair()
    out: dict[str, Any] = {
        "input": source,
        "cv2_threads": cv2.getNumThreads(),
        "load_average_1min": round(os.getloadavg()[0], 2),
        "cpu_count": os.cpu_count(),
        "estimators": {},
    }
    for method, options in ESTIMATORS:
        est = make_estimator(method, **options)
        n = repeats if method != "phase" else max(3, repeats // 10)
        ms, cpu_ms = _timed(lambda est=est: est(first, second), n)
        row = {
            "ms_per_pair": round(ms, 3),
            "pairs_per_s": round(1000.0 / ms, 1),
            "cpu_ms_per_pair": round(cpu_ms, 3),
        }
        if est.name in TARGET_PAIRS_PER_S:
            row["target_pairs_per_s"] = TARGET_PAIRS_PER_S[est.name]
            row["meets_target"] = bool(1000.0 / ms >= TARGET_PAIRS_PER_S[est.name])
        out["estimators"][est.name] = row
    return out


def bench_grid_and_truth(repeats: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """ms to sample a 320x240 field on the 5x4 grid (10% of its pixels unknown, and
    ``median_all_known``: none, as from DIS or Farneback), and to compute ground-truth flow."""
    rng = np.random.default_rng(1)
    dense = rng.normal(size=(240, 320, 2)).astype(np.float32)
    flow = dense.copy()
    flow[rng.random((240, 320)) < 0.1] = np.nan
    grid = {
        reducer: round(_median_ms(lambda r=reducer: sample_grid(flow, 4, 5, reducer=r), repeats), 4)
        for reducer in ("median", "mean", "point")
    }
    grid["median_all_known"] = round(_median_ms(lambda: sample_grid(dense, 4, 5), repeats), 4)
    K = np.array([[300.0, 0, 159.5], [0, 300.0, 119.5], [0, 0, 1]])
    depth = rng.uniform(1, 5, (240, 320)).astype(np.float32)
    pose1 = np.eye(4)
    pose1[:3, 3] = (0.01, 0, 0.02)
    truth_ms = _median_ms(lambda: ground_truth_flow(depth, np.eye(4), pose1, K, depth1=depth), 20)
    return {"ms_per_field_5x4": grid}, {"ms_per_320x240_pair": round(truth_ms, 3)}


def bench_middlebury() -> dict[str, Any]:
    """Errors of every estimator on the two shared Middlebury pairs."""
    if not DATA.is_dir():
        return {"skipped": f"no data at {DATA}"}
    table: dict[str, Any] = {}
    for name in ("Dimetrodon", "RubberWhale"):
        folder = DATA / name
        first, second = read_frame(folder / "frame10.png"), read_frame(folder / "frame11.png")
        gt = read_flo(folder / "flow10.flo")
        table[name] = {}
        for method, options in ESTIMATORS:
            est = make_estimator(method, **options)
            flow = est(first, second)
            errors = flow_errors(flow, gt)
            errors["epe_rmse"] = float(np.sqrt(np.nanmean(endpoint_errors(flow, gt) ** 2)))
            table[name][est.name] = {k: round(v, 4) for k, v in errors.items()}
        classical = [table[name][e]["aepe"] for e in ("dis-fast", "dis-medium", "farneback")]
        table[name]["phase_within_classical_aepe_range"] = bool(
            min(classical) * 0.8 <= table[name]["phase"]["aepe"] <= max(classical)
        )
        phase = table[name]["phase"]
        table[name]["phase_vs_published"] = {
            metric: {
                "range": list(published_range(name, metric)),
                "phase": phase[metric],
                "verdict": place_in_range(phase[metric], published_range(name, metric)),
            }
            for metric in ("aepe", "aae")
        }
    low, high = REFERENCES["opencv_rubberwhale_epe_rmse_bounds"]["range"]
    table["RubberWhale"]["phase_rmse_within_published_range"] = bool(
        low <= table["RubberWhale"]["phase"]["epe_rmse"] <= high
    )
    table["references"] = REFERENCES
    return table


def bench_simulated(seconds: float) -> dict[str, Any]:
    """AEPE against the simulator's ground truth on a short run of the default world."""
    try:
        from flowahead.io import Recording
        from flowahead.sim import SimConfig, simulate
    except ImportError as exc:  # the simulator is optional for this benchmark
        return {"skipped": f"simulator unavailable: {exc}"}
    with tempfile.TemporaryDirectory() as tmp:
        path = simulate(
            SimConfig(world_seed=0), seconds / 60.0, Path(tmp) / "run.h5", progress=False
        )
        rec = Recording.load(path, images=True, depth=True)
    K, poses = rec.intrinsics, rec.camera_pose
    gray = [to_gray(im) for im in rec.image]
    truths = [
        ground_truth_flow(rec.depth[n - 1], poses[n - 1], poses[n], K, depth1=rec.depth[n])
        for n in range(1, rec.n_frames)
    ]
    out: dict[str, Any] = {
        "world_seed": 0,
        "frames": rec.n_frames,
        "size": f"{rec.attrs['width']}x{rec.attrs['height']}",
        "median_true_flow_px": round(
            float(np.nanmedian(np.hypot(*np.moveaxis(np.stack(truths), -1, 0)))), 3
        ),
        "estimators": {},
    }
    for method, options in ESTIMATORS:
        est = make_estimator(method, **options)
        dense, grid, dens = [], [], []
        for n in range(1, rec.n_frames):
            flow = est(gray[n - 1], gray[n])
            errors = flow_errors(flow, truths[n - 1])
            dense.append(errors["aepe"])
            dens.append(errors["density"])
            grid.append(flow_errors(sample_grid(flow), sample_grid(truths[n - 1]))["aepe"])
        out["estimators"][est.name] = {
            "aepe_dense": round(float(np.nanmean(dense)), 4),
            "aepe_grid_5x4": round(float(np.nanmean(grid)), 4),
            "density": round(float(np.mean(dens)), 4),
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="fewer repeats, 2 s simulated")
    parser.add_argument("--sim-seconds", type=float, default=6.0, help="simulated run length")
    parser.add_argument("--no-sim", action="store_true", help="skip the simulated run")
    args = parser.parse_args()
    repeats = 20 if args.quick else 100
    grid, truth = bench_grid_and_truth(repeats)
    result = {
        "speed": bench_speed(repeats),
        "grid_sampling": grid,
        "ground_truth": truth,
        "middlebury": bench_middlebury(),
    }
    if not args.no_sim:
        result["simulated"] = bench_simulated(2.0 if args.quick else args.sim_seconds)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
