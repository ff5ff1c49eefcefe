"""What limits collision anticipation a second ahead, read from a finished sweep's cells.

Issue #12 point 4 asks for evidence, not a guess, of why recall at 1 s stays below 0.8. This
script reads each finished cell of one or more sweep folders (their held-out and learning
recordings and the learn stage's signals, nothing is re-simulated) and measures, pooled
over the cells' held-out bumps:

- ``online``: every anticipator as the pipeline scores it (threshold at ``--budget`` false
  alarms/min on its prequential learning-run signal), and the same signal with the
  threshold chosen on the held-out run itself at 0.5/min (``ceiling``: no rule that sets
  it beforehand can do better with that signal);
- ``batch``: is it the online learner? Logistic regression and gradient boosting
  (scikit-learn) fitted on the whole learning run on looming's own per-tick features of
  the flow now, their threshold chosen on cross-fitted scores (5 contiguous blocks);
- ``flow_source``: is it the optical flow? The largest upper-row expansion rate (3-sample
  mean) from the DIS flow and from the simulator's ground-truth flow, at the frames where
  the ground truth exists, scored the same way;
- ``approach``: the held-out bumps by how long the robot had been driving forward
  (odometry above 0.1 m/s) before contact, and the share of each the main looming signal
  warned at least 1 s ahead;
- ``contact_in_view``: for simulated recordings (camera poses and the world seed), whether
  the place the robot touched was in the camera's image 1 s before contact: the point of
  the touched piece's footprint nearest to the front bumper at contact, anywhere from the
  floor to the piece's top, projected with the recording's camera; bumps by that, and the
  share looming warned, with the touched pieces' kinds and how many met the bumper
  within 5 cm of its ends (a corner);
- ``per_world``: each cell's held-out bumps, how many of them were at the front with the
  touched place in view 1 s before (and of those, after at least 1 s of forward driving:
  the bumps a forward camera could warn of a second ahead), and how many each anticipator
  warned at least 1 s ahead at its online threshold (a world whose in-view share is below
  0.6 cannot reach 0.6 recall with the camera alone).

Prints one JSON object. Run ``python benchmarks/anticipation_limits.py SWEEP_DIR [...]
[--budget 1.0] [--out FILE]``; it reads only, so it can run on a sweep that is still going
(finished cells only; of cells of one world, delay and rate, the one finished last). Which
worlds a folder holds is in the output: keep tuning worlds (0-49) and judged ones (100 and
up) in separate calls.
"""

from __future__ import annotations

import argparse
import glob
import json
import sys
from pathlib import Path

import numpy as np
from sklearn.ensemble import HistGradientBoostingClassifier
from sklearn.linear_model import LogisticRegression

from flowahead.anticipation.looming import LoomingFeatures, cell_offsets, expansion_rates
from flowahead.evaluation.collision_metrics import (
    bump_onsets,
    bump_within,
    choose_threshold,
    collision_summary,
    contact_mask,
    lead_times,
)
from flowahead.evaluation.sweep_stats import bootstrap_ratio
from flowahead.files import atomic_path
from flowahead.io.recording import Recording
from flowahead.sim.robot import FRONT_BUMPER_X, CameraMount
from flowahead.sim.world import Piece, generate_room

CEILING_BUDGET = 0.5  # the false-alarm target
APPROACH_BINS_S = (0.0, 1.0, 1.5, 3.0, np.inf)
FORWARD_MPS = 0.1
FRONT_CONTACT_M = 0.08  # a touched piece this near the front bumper's face


def finished_cells(folder: Path) -> list[Path]:
    """Cells with a learn stage and both recordings; of cells of the same world, delay and
    rate (run at other code versions or lengths) the one finished last, so that no world's
    bumps are counted twice."""
    newest: dict[str, tuple[float, Path]] = {}
    for cell in sorted(folder.glob("cells/*/")):
        cache = cell / "cache"
        if not (
            (cell / "cell.json").is_file()
            and glob.glob(str(cache / "learn-*/arrays.npz"))
            and glob.glob(str(cache / "data-learn-*/run.h5"))
            and glob.glob(str(cache / "data-test-*/run.h5"))
        ):
            continue
        source = json.loads((cell / "cell.json").read_text())["settings"]["source"]
        settings = json.dumps(
            [source.get(k) for k in ("world_seed", "actuation_delay_s", "rate_hz", "path")]
        )
        when = (cell / "cell.json").stat().st_mtime
        if settings not in newest or when > newest[settings][0]:
            newest[settings] = (when, cell)
    return sorted(cell for _, cell in newest.values())


def _one(cell: Path, pattern: str) -> Path:
    return Path(sorted(glob.glob(str(cell / "cache" / pattern)))[0])


def looming_features(rec: Recording) -> np.ndarray:
    """LoomingFeatures (flow now, no forecast) of every tick."""
    cam = rec.camera
    feats = LoomingFeatures(
        tuple(rec.grid),
        int(rec.attrs["width"]),
        int(rec.attrs["height"]),
        cam.cx,
        cam.cy,
        rec.rate_hz,
    )
    return np.array([feats.step(rec.flow[t], rec.velocity[t]) for t in range(rec.n_frames)])


def batch_scores(
    learn_x: np.ndarray, learn_bump: np.ndarray, test_x: np.ndarray, rate_hz: float, make
) -> tuple[np.ndarray, np.ndarray]:
    """Cross-fitted learning-run scores and held-out scores of a classifier of 'a bump
    onset within 2 s' (contact ticks left out of the fit)."""
    y = bump_within(learn_bump, rate_hz, 2.0)
    keep = ~contact_mask(learn_bump, rate_hz) & ~np.asarray(learn_bump, dtype=bool)
    mu, sd = learn_x.mean(axis=0), learn_x.std(axis=0) + 1e-9
    zl, zt = (learn_x - mu) / sd, (test_x - mu) / sd
    n = len(zl)
    block = np.arange(n) * 5 // n
    oof = np.zeros(n)
    for k in range(5):
        fit = (block != k) & keep
        if y[fit].any() and not y[fit].all():
            oof[block == k] = make().fit(zl[fit], y[fit]).predict_proba(zl[block == k])[:, 1]
    if not (y[keep].any() and not y[keep].all()):
        return oof, np.zeros(len(zt))
    return oof, make().fit(zl[keep], y[keep]).predict_proba(zt)[:, 1]


def upper_expansion(rec: Recording, flow: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Largest upper-row du/dx (1/s) at ``frames``, 3-sample running mean."""
    cam = rec.camera
    x, y = cell_offsets(rec.grid, int(rec.attrs["width"]), int(rec.attrs["height"]), cam.cx, cam.cy)
    upper = max(1, rec.grid[0] // 2)
    e = np.array([expansion_rates(flow[t], x, y, rec.rate_hz)[0][:upper].max() for t in frames])
    return np.convolve(e, np.ones(3) / 3.0, mode="full")[: len(e)]


def warned_at_1s(leads: np.ndarray) -> np.ndarray:
    """Which bumps an alarm warned at least 1 s ahead (``lead_times``: NaN = never warned)."""
    return np.nan_to_num(leads, nan=-1.0) >= 1.0 - 1e-9


def forward_run_s(velocity: np.ndarray, onset: int, rate_hz: float) -> float:
    """Seconds the robot had been driving forward when the bump started."""
    fwd = np.nan_to_num(velocity[:onset, 0]) > FORWARD_MPS
    run = 0
    while run < onset and fwd[onset - 1 - run]:
        run += 1
    return run / rate_hz


def nearest_point(piece: Piece, xy: np.ndarray) -> np.ndarray:
    """The point of a piece's footprint (a rectangle, a circle for cylinders) nearest xy."""
    centre = np.asarray(piece.center, dtype=float)
    d = np.asarray(xy, dtype=float) - centre
    if piece.kind == "cylinder":
        r = np.hypot(*d)
        return centre + d * min(1.0, piece.half[0] / r) if r > 0 else centre
    c, s = np.cos(piece.yaw), np.sin(piece.yaw)
    local = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
    local = np.clip(local, -np.asarray(piece.half), np.asarray(piece.half))
    return centre + np.array([c * local[0] - s * local[1], s * local[0] + c * local[1]])


def touched(pieces: list[Piece], pose: np.ndarray) -> tuple[Piece, np.ndarray, float, float]:
    """The piece nearest the front bumper's face at a camera pose, its nearest point, that
    point's distance from the face and where along the face (metres from its middle)."""
    heading = pose[:2, 2] / np.hypot(*pose[:2, 2])  # the optical axis on the floor
    left = np.array([-heading[1], heading[0]])
    axle = pose[:2, 3] - CameraMount().forward * heading
    face = [(axle + FRONT_BUMPER_X * heading + k * left, k) for k in np.linspace(-0.19, 0.19, 9)]
    dist, i, f, k = min(
        (
            (float(np.hypot(*(nearest_point(p, f) - f))), i, f, k)
            for i, p in enumerate(pieces)
            for f, k in face
        ),
        key=lambda t: t[0],
    )
    return pieces[i], nearest_point(pieces[i], f), dist, abs(float(k))


def in_view(rec: Recording, pose: np.ndarray, xy: np.ndarray, top: float) -> bool:
    """Whether any point of the vertical segment at xy from the floor to ``top`` projects
    inside the image of a camera at ``pose`` (camera-to-world, OpenCV frame)."""
    cam = rec.camera
    w, h = int(rec.attrs["width"]), int(rec.attrs["height"])
    for z in np.linspace(0.0, top, 25):
        pc = pose[:3, :3].T @ (np.array([xy[0], xy[1], z]) - pose[:3, 3])
        if pc[2] > 1e-3:
            u, v = cam.fx * pc[0] / pc[2] + cam.cx, cam.fy * pc[1] / pc[2] + cam.cy
            if -0.5 <= u <= w - 0.5 and -0.5 <= v <= h - 0.5:
                return True
    return False


class Pool:
    """Recall pooled over bumps (as the sweep pools it), mean false alarms/min and PR-AUC
    over cells."""

    def __init__(self) -> None:
        self.rows: dict[str, list[dict[str, float]]] = {}

    def add(self, key: str, summary: dict[str, float]) -> None:
        self.rows.setdefault(key, []).append(summary)

    def result(self) -> dict[str, dict[str, float]]:
        out = {}
        for key, rows in self.rows.items():
            recall = bootstrap_ratio(
                [r["recall_at_1s"] for r in rows], [r["n_bumps"] for r in rows]
            )
            out[key] = {
                "cells": len(rows),
                "bumps": int(recall["events"]),
                "recall_at_1s": float("nan") if recall["pooled"] is None else recall["pooled"],
                "false_alarms_per_min": float(np.mean([r["false_alarms_per_min"] for r in rows])),
                "pr_auc_2s": float(np.nanmean([r["pr_auc_2s"] for r in rows])),
            }
        return out


def analyse(cells: list[Path], budget: float) -> dict:
    online, batch, source = Pool(), Pool(), Pool()
    approach: dict[str, list[int]] = {}
    view: dict[str, dict] = {}
    per_world: list[dict] = []
    worlds: set[int] = set()
    for cell in cells:
        settings = json.loads((cell / "cell.json").read_text())["settings"]
        worlds.add(int(settings["source"]["world_seed"]))
        learn = Recording.load(_one(cell, "data-learn-*/run.h5"))
        test = Recording.load(_one(cell, "data-test-*/run.h5"))
        rate = learn.rate_hz
        arrays = np.load(_one(cell, "learn-*/arrays.npz"))
        names = [k[len("signal_") :] for k in arrays.files if k.startswith("signal_")]
        thresholds = {}
        for name in names:
            ls, ts = arrays["learn_signal_" + name], arrays["signal_" + name]
            thr = thresholds[name] = choose_threshold(ls, learn.bump, rate, budget)
            online.add(name, collision_summary(ts, test.bump, rate, thr))
            best = choose_threshold(ts, test.bump, rate, CEILING_BUDGET)
            online.add(name + "_ceiling", collision_summary(ts, test.bump, rate, best))
        xl, xt = looming_features(learn), looming_features(test)
        for label, make in (
            ("logistic", lambda: LogisticRegression(C=1.0, max_iter=2000)),
            (
                "boosting",
                lambda: HistGradientBoostingClassifier(
                    max_iter=200, learning_rate=0.05, max_leaf_nodes=15
                ),
            ),
        ):
            oof, st = batch_scores(xl, learn.bump, xt, rate, make)
            thr = choose_threshold(oof, learn.bump, rate, budget)
            batch.add(label, collision_summary(st, test.bump, rate, thr))
        if learn.flow_gt is not None and test.flow_gt is not None:
            il = np.flatnonzero(np.isfinite(learn.flow_gt).reshape(learn.n_frames, -1).all(1))
            it = np.flatnonzero(np.isfinite(test.flow_gt).reshape(test.n_frames, -1).all(1))
            step = int(np.median(np.diff(it))) if it.size > 1 else 1
            lb = np.array([learn.bump[i : i + step].any() for i in il])
            tb = np.array([test.bump[i : i + step].any() for i in it])
            for key, fl, ft in (
                ("dis", learn.flow, test.flow),
                ("ground_truth", learn.flow_gt, test.flow_gt),
            ):
                sl, st = upper_expansion(learn, fl, il), upper_expansion(test, ft, it)
                thr = choose_threshold(sl, lb, rate / step, budget)
                source.add(key, collision_summary(st, tb, rate / step, thr))
        simulated = test.camera_pose is not None and "world_seed" in test.attrs
        pieces = generate_room(int(test.attrs["world_seed"])).pieces if simulated else []
        onsets = bump_onsets(test.bump, rate, 1.0)
        warned_by = {
            name: warned_at_1s(
                lead_times(arrays["signal_" + name] >= thresholds[name], test.bump, rate)
            )
            for name in names
        }
        seen = 0 if simulated else None  # whether the contact was in view needs the world
        world = {
            "world": int(settings["source"]["world_seed"]),
            "delay_s": float(settings["source"]["actuation_delay_s"]),
            "bumps": len(onsets),
            "front_in_view_1s_before": seen,
            "front_in_view_after_1s_forward": seen,
            **{f"{name}_warned_at_1s": int(w.sum()) for name, w in warned_by.items()},
        }
        per_world.append(world)
        if "looming" in names:
            for onset, warned in zip(onsets, warned_by["looming"], strict=True):
                run = forward_run_s(test.velocity, int(onset), rate)
                i = int(np.searchsorted(APPROACH_BINS_S, run, side="right")) - 1
                lo, hi = APPROACH_BINS_S[i], APPROACH_BINS_S[i + 1]
                key = f"{lo:g}-{hi:g} s" if np.isfinite(hi) else f">= {lo:g} s"
                row = approach.setdefault(key, [0, 0])
                row[0] += 1
                warned = int(warned)
                row[1] += warned
                if simulated:
                    piece, point, gap, along = touched(pieces, test.camera_pose[onset])
                    before = max(0, int(onset) - int(round(rate)))
                    if gap > FRONT_CONTACT_M:
                        key = "not at the front bumper"
                    elif in_view(test, test.camera_pose[before], point, piece.height):
                        key = "front, in view 1 s before"
                        world["front_in_view_1s_before"] += 1
                        world["front_in_view_after_1s_forward"] += int(run >= 1.0)
                    else:
                        key = "front, out of view 1 s before"
                    v = view.setdefault(key, {"bumps": 0, "warned": 0, "corner": 0, "kinds": {}})
                    v["bumps"] += 1
                    v["warned"] += warned
                    v["corner"] += int(along > 0.14)
                    v["kinds"][piece.kind] = v["kinds"].get(piece.kind, 0) + 1
    return {
        "worlds": sorted(worlds),
        "cells": len(cells),
        "cell_keys": [c.name for c in cells],
        "budget_false_alarms_per_min": budget,
        "online": online.result(),
        "batch_on_looming_features": batch.result(),
        "flow_source": source.result(),
        "approach_forward_run": {
            k: {"bumps": v[0], "looming_recall_at_1s": v[1] / v[0]}
            for k, v in sorted(approach.items())
        },
        "contact_in_view_1s_before": {
            k: {
                "bumps": v["bumps"],
                "looming_recall_at_1s": v["warned"] / v["bumps"],
                "at_a_bumper_corner": v["corner"],
                "touched": v["kinds"],
            }
            for k, v in sorted(view.items())
        },
        "per_world": sorted(per_world, key=lambda w: (w["world"], w["delay_s"])),
    }


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("folders", nargs="+", type=Path, help="sweep folders (flowahead sweep --out)")
    p.add_argument("--budget", type=float, default=1.0, help="false alarms/min on learning")
    p.add_argument("--out", type=Path, help="also write the JSON here")
    a = p.parse_args(argv)
    cells = [c for f in a.folders for c in finished_cells(f)]
    if not cells:
        sys.exit(f"error: no finished cell under {', '.join(map(str, a.folders))}")
    result = analyse(cells, a.budget)
    text = json.dumps(result, indent=1)
    print(text)
    if a.out:
        with atomic_path(a.out) as tmp:  # a run that dies leaves the earlier file whole
            tmp.write_text(text + "\n")


if __name__ == "__main__":
    main()
