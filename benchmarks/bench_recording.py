"""The recording path: `flowahead flow` frames/s and `demo --recording` wall time, by stage.

Issue #13's targets: DIS fast on a 320x240 recording at least 200 frames/s on 2 cores, and
`flowahead demo --recording` on an 8-minute 15 Hz recording within 3 minutes.

The recording is simulated once (world 104, actuation delay 0.47 s: a world and a delay no
setting was tuned on; 320x240 at 15 Hz, with depth and camera poses) and kept with
``--keep DIR``. Two shapes of it are timed:

- ``simulated``: as written, so `flow` also computes the ground-truth flow from depth;
- ``camera_only``: the same frames without depth and poses, as a real robot's recording.

`flow` runs on one process and on every core (``--jobs``, where the code has it); `demo
--recording` runs as a subprocess on the simulated shape, with its own progress bars off,
and the seconds of each stage are read from its cache (stage.json).

Prints one JSON object. Run ``python benchmarks/bench_recording.py [--quick] [--minutes 8]
[--keep DIR] [--no-demo]`` (``--quick``: a 1-minute recording, `flow` only); the same
script on another checkout (``PYTHONPATH=OTHER/src``) gives the figures to compare with.
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("FLOWAHEAD_NO_PROGRESS", "1")

import h5py  # noqa: E402
import hdf5plugin  # noqa: E402, F401  (the frames' Blosc filter)

import flowahead  # noqa: E402
from flowahead.evaluation.flow_extraction import extract_flow  # noqa: E402
from flowahead.files import atomic_path  # noqa: E402
from flowahead.io import Recording  # noqa: E402

WORLD, DELAY_S = 104, 0.47


def simulated(folder: Path, minutes: float) -> Path:
    """The benchmark's recording (simulated once, then reused from ``folder``)."""
    path = folder / f"world{WORLD}_{minutes:g}min.h5"
    if not path.exists():
        cmd = [sys.executable, "-m", "flowahead", "simulate", "--minutes", str(minutes)]
        cmd += ["--world-seed", str(WORLD), "--actuation-delay", str(DELAY_S)]
        subprocess.run([*cmd, "--out", str(path)], check=True, capture_output=True)
    return path


def camera_only(src: Path, dst: Path) -> Path:
    """A copy of ``src`` without depth and camera poses (chunks copied, not decoded)."""
    if not dst.exists():  # written beside, renamed when whole: a kept copy is never torn
        with atomic_path(dst) as tmp, h5py.File(src, "r") as a, h5py.File(tmp, "w") as b:
            for name in a:
                if name not in ("depth", "camera_pose", "flow", "flow_gt"):
                    a.copy(a[name], b, name)
            b.attrs.update(a.attrs)
    return dst


def time_flow(path: Path, out: Path, jobs: int | None) -> dict[str, float]:
    kw = {"jobs": jobs} if "jobs" in inspect.signature(extract_flow).parameters else {}
    start = time.perf_counter()
    extract_flow(path, "dis", out=out, progress=False, **kw)
    seconds = time.perf_counter() - start
    n = Recording.load(out).n_frames
    out.unlink()
    return {"seconds": round(seconds, 2), "frames": n, "frames_per_s": round(n / seconds, 1)}


def time_demo(path: Path, out: Path) -> dict[str, object]:
    cmd = [sys.executable, "-m", "flowahead", "demo", "--recording", str(path), "--out", str(out)]
    start = time.perf_counter()
    done = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"demo failed ({done.returncode}):\n{done.stderr[-3000:]}")
    stages = {}
    for f in sorted((out / "cache").glob("*/stage.json")):
        rec = json.loads(f.read_text())
        stages[rec["name"]] = round(float(rec["seconds"]), 1)
    return {"wall_s": round(wall, 1), "stages_s": stages}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=8.0, help="recording length")
    parser.add_argument("--keep", type=Path, help="folder keeping the simulated recording")
    parser.add_argument("--no-demo", action="store_true", help="time `flow` only")
    parser.add_argument("--quick", action="store_true", help="1 minute, `flow` only")
    args = parser.parse_args()
    if args.quick:
        args.minutes, args.no_demo = 1.0, True
    cores = len(os.sched_getaffinity(0))
    report: dict[str, object] = {
        "code": str(Path(flowahead.__file__).parent),
        "cores": cores,
        "load_before": os.getloadavg()[0],
        "minutes": args.minutes,
        "targets": {"flow_frames_per_s_dis_320x240": 200, "demo_recording_8min_s": 180},
    }
    with tempfile.TemporaryDirectory() as tmp:
        keep = args.keep or Path(tmp)
        keep.mkdir(parents=True, exist_ok=True)
        sim = simulated(keep, args.minutes)
        cam = camera_only(sim, keep / (sim.stem + "_camera_only.h5"))
        flow = {}
        for shape, path in (("camera_only", cam), ("simulated", sim)):
            for jobs in (1, cores):
                flow[f"{shape}_jobs{jobs}"] = time_flow(path, Path(tmp) / "flow.h5", jobs)
        report["flow_dis_fast"] = flow
        if not args.no_demo:
            report["demo_recording"] = time_demo(sim, Path(tmp) / "demo")
    report["load_after"] = os.getloadavg()[0]
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
