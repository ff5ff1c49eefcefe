"""Making the data of a pipeline run: simulated runs (flow computed online) or an imported
Recording split in time, each a cached stage.

A simulated run computes grid flow (the chosen estimator) and ground-truth grid flow in the
simulator's frame hook, so neither images nor depth need be stored; a few held-out camera
frames are kept for the report. The held-out run simulates in a second process while this
one simulates the learning run. With a Recording (real or imported data) the run is split in
time instead (the first minutes / (minutes + test_minutes) to learn), flow computed if missing.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from flowahead.camera import Intrinsics
from flowahead.errors import FlowaheadError
from flowahead.evaluation.cache import Stage, StageCache, code_version, stage_key
from flowahead.evaluation.settings import RecordingSource, RunSettings
from flowahead.files import load_npz, read_json, save_npz, write_json
from flowahead.grid import Grid
from flowahead.io.recording import Recording
from flowahead.progress import say


class OnlineFlow:
    """The simulator's frame hook: grid flow and (every few frames) ground-truth grid flow.

    Flow is timed on its own so that ``flow_ms_per_frame`` is the estimator's cost, not the
    ground truth's. Every ``frame_every``-th camera frame is kept for the report.
    """

    def __init__(
        self,
        method: str,
        grid: Grid,
        K: np.ndarray,
        *,
        gt_every: int,
        frame_every: int = 0,
    ) -> None:
        from flowahead.vision import GridFlowExtractor

        self.extractor = GridFlowExtractor(method, grid)
        self.K = K
        self.gt_every = max(1, int(gt_every))
        self.frame_every = int(frame_every)
        self.flow_seconds = 0.0
        self.n_flow = 0
        self.frames: dict[int, np.ndarray] = {}
        self._prev: tuple[np.ndarray, np.ndarray] | None = None

    def __call__(self, n: int, obs: Mapping[str, Any], info: Mapping[str, Any]) -> dict[str, Any]:
        from flowahead.vision import ground_truth_flow, sample_grid

        start = time.perf_counter()
        flow, _ = self.extractor.step(obs["image"])
        if n > 0:
            self.flow_seconds += time.perf_counter() - start
            self.n_flow += 1
        rows, cols = self.extractor.grid
        gt = np.full((rows, cols, 2), np.nan, np.float32)
        if self._prev is not None and n % self.gt_every == 0:
            dense = ground_truth_flow(
                self._prev[0], self._prev[1], obs["camera_pose"], self.K, depth1=obs["depth"]
            )
            gt = sample_grid(
                dense,
                rows,
                cols,
                reducer=self.extractor.reducer,
                min_valid=self.extractor.min_valid,
            )
        self._prev = (obs["depth"], obs["camera_pose"])
        if self.frame_every and n % self.frame_every == 0:
            self.frames[n] = np.array(obs["image"], copy=True)
        return {"flow": flow, "flow_gt": gt}

    @property
    def ms_per_frame(self) -> float:
        """Mean estimator + grid sampling time per frame pair."""
        return 1000.0 * self.flow_seconds / max(self.n_flow, 1)


def simulate_run(folder: Path, params: Mapping[str, Any], *, progress: bool = True) -> None:
    """Build a ``data`` stage by simulation: folder/run.h5, flow timing, kept frames."""
    from flowahead.sim import SimConfig, simulate

    config = SimConfig(
        world_seed=params["world_seed"],
        rate_hz=params["rate_hz"],
        width=params["width"],
        height=params["height"],
        actuation_delay_s=params["actuation_delay_s"],
        driver_seed=params["driver_seed"],
    )
    K = Intrinsics.from_fov(config.width, config.height, fovy_deg=config.fovy_deg).matrix()
    hook = OnlineFlow(
        params["flow_method"],
        Grid.of(params["grid"]),
        K,
        gt_every=params["gt_every"],
        frame_every=params["frame_every"],
    )
    attrs = {
        "grid": np.array(params["grid"], np.int64),
        "flow_method": params["flow_method"],
        "flow_gt_every": params["gt_every"],
    }
    simulate(
        config,
        params["minutes"],
        folder / "run.h5",
        images=False,
        depth=False,
        camera_pose=True,
        extra_streams=("flow", "flow_gt"),
        extra_attrs=attrs,
        frame_hook=hook,
        progress=progress,
    )
    write_json(folder / "flow.json", {"flow_ms_per_frame": hook.ms_per_frame})
    idx = np.array(sorted(hook.frames), np.int64)
    images = np.stack([hook.frames[i] for i in idx]) if len(idx) else np.zeros((0, 1, 1, 3))
    save_npz(folder / "frames.npz", index=idx, images=images.astype(np.uint8))


def _simulate_in_child(root: str, name: str, params: dict[str, Any]) -> None:
    """Entry point of the child process: build a simulated ``data`` stage, no progress bars."""
    StageCache(root).run(name, params, lambda d: simulate_run(d, params, progress=False))


def _start_child_simulation(root: Path, name: str, params: Mapping[str, Any]):
    """Simulate a ``data`` stage in a separate Python process (its own GL context)."""
    import subprocess
    import sys

    code = (
        "import json, sys; from flowahead.evaluation.data import _simulate_in_child; "
        "_simulate_in_child(*json.loads(sys.argv[1]))"
    )
    env = {**os.environ, "FLOWAHEAD_NO_PROGRESS": "1"}
    return subprocess.Popen(
        [sys.executable, "-c", code, json.dumps([str(root), name, params])],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


def import_recording(folder: Path, params: Mapping[str, Any], source: Path) -> None:
    """Build the ``data`` stages of a real/imported Recording: flow if missing, time split."""
    from flowahead.evaluation.flow_extraction import extract_flow

    rec = Recording.load(source)
    ms = rec.attrs.get("flow_ms_per_frame")
    grid = Grid.of(params["grid"])
    if rec.flow is None or rec.grid != grid:
        if not rec.has("image"):
            raise FlowaheadError(f"{source}: recording has neither 'flow' nor 'image'")
        full = extract_flow(source, params["flow_method"], grid, out=folder / "full.h5")
        rec = Recording.load(full)
        ms = rec.attrs.get("flow_ms_per_frame")
    n = rec.n_frames
    split = int(round(n * params["learn_share"]))
    if split < 60 or n - split < 30:
        raise FlowaheadError(f"{source}: {n} frames are too few to learn and hold out")
    learn, test = rec.slice(0, split), rec.slice(split, n)
    test = test.with_streams(time=test.time - test.time[0])
    (folder / "learn").mkdir()
    (folder / "test").mkdir()
    learn.save(folder / "learn" / "run.h5")
    test.save(folder / "test" / "run.h5")
    for sub in ("learn", "test"):
        write_json(folder / sub / "flow.json", {"flow_ms_per_frame": ms})
    save_npz(
        folder / "learn" / "frames.npz",
        index=np.zeros(0, np.int64),
        images=np.zeros((0, 1, 1, 3), np.uint8),
    )
    idx = np.arange(0, n - split, params["frame_every"], dtype=np.int64)
    images = np.zeros((0, 1, 1, 3), np.uint8)
    if rec.has("image") and len(idx):
        images = np.stack([rec.read_images(split + i, split + i + 1)[0] for i in idx])
    else:
        idx = idx[:0]
    save_npz(folder / "test" / "frames.npz", index=idx, images=images)


@dataclass
class RunData:
    """A learning or held-out run as the later stages need it."""

    rec: Recording
    flow_ms_per_frame: float | None
    frame_index: np.ndarray
    frame_images: np.ndarray


def load_run(folder: Path) -> RunData:
    """A data stage's run folder (run.h5, flow.json, frames.npz) as RunData."""
    frames = load_npz(folder / "frames.npz")
    ms = read_json(folder / "flow.json").get("flow_ms_per_frame")
    return RunData(Recording.load(folder / "run.h5"), ms, frames["index"], frames["images"])


def data_stages(cache: StageCache, s: RunSettings, stages: list[Stage]) -> tuple[RunData, RunData]:
    """The learning and held-out runs (simulated in parallel, or imported), as stages."""
    common = {
        "flow_method": s.flow_method,
        "grid": list(s.grid),
        "frame_every": s.frame_every,
        # the code that makes the runs: simulator, flow, recordings, and this module and
        # flow_extraction, which drive them
        "version": code_version(
            "sim", "vision", "io", "evaluation/data", "evaluation/flow_extraction"
        ),
    }
    if isinstance(s.source, RecordingSource):
        source = Path(s.source.path)
        params = {**common, "learn_share": s.minutes / (s.minutes + s.test_minutes)}
        stage = cache.run(
            "data-import", params, lambda d: import_recording(d, params, source), inputs=[source]
        )
        stages.append(stage)
        return load_run(stage.path / "learn"), load_run(stage.path / "test")
    world = s.source
    sim = {**common, **asdict(world)}
    learn_p = {
        **sim,
        "minutes": s.minutes,
        "driver_seed": world.world_seed + 1000,
        "frame_every": 0,
    }
    test_p = {**sim, "minutes": s.test_minutes, "driver_seed": world.world_seed + 2000}
    learn, test = _simulate_pair(cache, learn_p, test_p)
    stages += [learn, test]
    return load_run(learn.path), load_run(test.path)


def _simulate_pair(cache: StageCache, learn_p: dict, test_p: dict) -> tuple[Stage, Stage]:
    """The learning run here and, at the same time, the held-out run in a second process."""
    child = None
    if cache.lookup("data-test", stage_key("data-test", test_p)) is None:
        child = _start_child_simulation(cache.build_root("data-test"), "data-test", test_p)
    try:
        learn = cache.run("data-learn", learn_p, lambda d: simulate_run(d, learn_p))
        if child is not None:
            say("[dim]waiting for the held-out simulation ...[/dim]")
            _, err = child.communicate()
            if child.returncode != 0:
                last = (err.strip().splitlines() or ["no output"])[-1]
                raise FlowaheadError(f"held-out simulation failed: {last}")
    finally:
        if child is not None and child.poll() is None:
            child.terminate()
            child.wait()
    test = cache.run("data-test", test_p, lambda d: simulate_run(d, test_p))
    if child is not None:  # built just now by the child, not reused
        test = replace(test, reused=False)
    return learn, test


def true_delay_frames(rec: Recording) -> int | None:
    """The simulator's actuation delay in frames, or None for real data."""
    delay = rec.attrs.get("actuation_delay_s")
    return None if delay is None else int(round(float(delay) * rec.rate_hz))
