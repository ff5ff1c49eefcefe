"""A finished pipeline run's held-out run as a Rerun recording (``flowahead demo --rerun``).

Everything comes from the run folder's saved files, nothing is recomputed: the held-out
flow, the forecasts T ahead and each anticipator's signal (results.npz), the thresholds
and the main anticipator (results.json), the camera frames the data stage kept and, for a
simulated run, the room and the path (the held-out Recording's camera poses). The entity
paths are those of ``flowahead live`` (:mod:`flowahead.live.viz`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from flowahead.anticipation.forecast import Forecast
from flowahead.errors import FlowaheadError
from flowahead.live.session import Tick

RRD_NAME = "heldout.rrd"


def held_out_folder(run_dir: Path, n_frames: int) -> Path | None:
    """The data stage folder holding the held-out run (run.h5, frames.npz), if cached."""
    cache = Path(run_dir) / "cache"
    candidates = sorted(
        [*cache.glob("data-test-*"), *(p / "test" for p in cache.glob("data-import-*"))],
        key=lambda p: p.stat().st_mtime,
        reverse=True,
    )
    from flowahead.io.recording import Recording

    for folder in candidates:
        if (folder / "run.h5").is_file():
            if Recording.load(folder / "run.h5").n_frames == n_frames:
                return folder
    return None


def log_run(run_dir: str | Path, rrd: str | Path) -> Path:
    """Write the held-out run of ``run_dir`` (a ``flowahead demo`` folder) to ``rrd``.

    Returns
    -------
    Path
        ``rrd``, written atomically.
    """
    from flowahead.evaluation.results import load_run
    from flowahead.files import load_npz
    from flowahead.live.viz import RerunLog

    run_dir = Path(run_dir)
    result, _, arrays = load_run(run_dir)
    names = [k.removeprefix("signal_") for k in arrays if k.startswith("signal_")]
    if not names or "flow_test" not in arrays:
        raise FlowaheadError(f"{run_dir}: results.npz holds no held-out signals to replay")
    flow, pred = arrays["flow_test"], arrays["predicted_test"]
    times, bump = arrays["time_test"], arrays["bump_test"].astype(bool)
    thresholds = {
        n: (
            float(result.collision[n].threshold)
            if n in result.collision and result.collision[n].threshold is not None
            else np.inf
        )
        for n in names
    }
    main = result.main_anticipator if result.main_anticipator in names else names[0]
    folder = held_out_folder(run_dir, len(times))
    images: dict[int, np.ndarray] = {}
    path_xy = layout = None
    if folder is not None:
        frames = load_npz(folder / "frames.npz")
        images = {int(i): im for i, im in zip(frames["index"], frames["images"], strict=True)}
        from flowahead.io.recording import Recording

        rec = Recording.load(folder / "run.h5")
        if "world_seed" in rec.attrs and rec.camera_pose is not None:
            from flowahead.sim.world import generate_room

            layout = generate_room(int(rec.attrs["world_seed"]))
            path_xy = np.asarray(rec.camera_pose)[:, :2, 3]
    n_comp = int(result.with_action.n_components or 0)
    log = RerunLog(
        save=rrd,
        names=names,
        width=result.width,
        height=result.height,
        with_map=layout is not None,
        application_id="flowahead-demo",
    )
    with log:
        if layout is not None:
            log.room(layout)
        empty = np.zeros(0)
        for t in range(len(times)):
            mean = pred[t] if np.isfinite(pred[t]).any() else flow[t]
            tick = Tick(
                frame=t,
                time=float(times[t]),
                flow=flow[t],
                forecast=Forecast(mean, empty, empty.astype(np.int64), result.horizon_frames, dict),
                danger={n: float(arrays[f"signal_{n}"][t]) for n in names},
                thresholds=thresholds,
                main=main,
                n_components=n_comp,
            )
            if path_xy is not None:
                log.pose(t, tick.time, *path_xy[t])
            log.tick(tick, image=images.get(t), bump=bool(bump[t]))
    return Path(rrd)


def run_folder_rrd(run_dir: str | Path) -> Path:
    """RUN_DIR/heldout.rrd, written from the run's files when missing or older than them."""
    run_dir = Path(run_dir)
    rrd = run_dir / RRD_NAME
    sources = [run_dir / "results.json", run_dir / "results.npz"]
    if not all(p.is_file() for p in sources):
        raise FlowaheadError(f"{run_dir}: no results.json/results.npz; run `flowahead demo` first")
    newest = max(p.stat().st_mtime for p in sources)
    if not rrd.is_file() or rrd.stat().st_mtime < newest:
        log_run(run_dir, rrd)
    return rrd
