"""The typed, versioned result of one pipeline run, and the views written from it.

:class:`RunResult` holds every number a run measured (alignment, prediction with and without
action, baselines, the model-size sweep, the learning curve, each collision anticipator,
flow accuracy, timings) with the settings that produced it. It round-trips through JSON
(``to_dict`` / ``from_dict``); ``metrics()`` is the metrics.json contract
(docs/architecture.md); the report and the sweep read nothing else. :class:`FigureData`
holds what only the figures need besides the arrays of results.npz (conditioning regions,
frame titles, top-down maps).
"""

from __future__ import annotations

import os
import uuid
import zipfile
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from flowahead.errors import FlowaheadError
from flowahead.evaluation.figure_data import CONDITIONAL_HORIZONS, FLOOR_ROWS
from flowahead.evaluation.settings import RunSettings
from flowahead.files import load_npz, read_json, save_npz, write_json

RESULT_VERSION = 1
RESULTS_JSON = "results.json"
RESULTS_NPZ = "results.npz"
#: The key under which results.json and results.npz carry the token that pairs them.
PAIR_KEY = "pair_token"
COLLISION_CONTRACT = (
    "n_bumps",
    "recall_at_1s",
    "median_lead_s",
    "false_alarms_per_min",
    "pr_auc_2s",
)


class ResultsError(FlowaheadError, ValueError):
    """A saved result cannot be read (wrong version, missing field)."""


@dataclass(frozen=True)
class Alignment:
    """The delay estimate (frames) with its curves and uncertainty (alignment.DelayEstimate).

    ``log_likelihood`` is the estimator's curve (its argmax is ``best_frames``),
    ``paper_log_likelihood`` the paper's criterion, drawn beside it.
    """

    candidates_frames: tuple[int, ...]
    log_likelihood: tuple[float | None, ...]
    best_frames: int
    true_frames: float | None
    frames_used: int
    paper_log_likelihood: tuple[float | None, ...] | None = None
    segment_estimates: tuple[int, ...] = ()
    uncertainty_frames: float | None = None
    ambiguous: bool = False
    verdict: str = ""

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Alignment:
        paper = d.get("paper_log_likelihood")
        return cls(
            **{
                **d,
                "candidates_frames": tuple(d["candidates_frames"]),
                "log_likelihood": tuple(d["log_likelihood"]),
                "paper_log_likelihood": None if paper is None else tuple(paper),
                "segment_estimates": tuple(d.get("segment_estimates", ())),
            }
        )

    @property
    def paper_best_frames(self) -> int | None:
        """argmax of the paper's curve."""
        if self.paper_log_likelihood is None:
            return None
        values = np.array([np.nan if v is None else v for v in self.paper_log_likelihood])
        return int(self.candidates_frames[int(np.nanargmax(values))])


@dataclass(frozen=True)
class Prediction:
    """Held-out prediction scores of one model (protocols.PredictionScores' numbers)."""

    aepe: float | None
    aepe_naive: float | None
    relative_reduction: float | None
    log_likelihood_ratio: float | None
    median_log_likelihood_ratio: float | None
    n_components: int | None
    aae_deg: float | None = None
    aae_naive_deg: float | None = None
    n_frames: int | None = None
    interval_coverage_90: float | None = None
    mass_share_90: float | None = None

    @classmethod
    def of(cls, scores: Any, *, mixture: bool = True) -> Prediction:
        """From a PredictionScores (``mixture=False``: no components, e.g. ridge)."""
        m = scores.to_metrics()
        if not mixture:
            m["n_components"] = m["mass_share_90"] = None
        return cls(**{f.name: m[f.name] for f in fields(cls)})


@dataclass(frozen=True)
class ModelRow:
    """One predictor of the baselines table or one point of the model-size sweep."""

    name: str
    key: str
    action: bool
    scores: Prediction
    seconds: float | None = None
    initial_std: float | None = None
    configuration: str | None = None  # a sweep row's forecaster: "default" or "paper"


@dataclass(frozen=True)
class Collision:
    """Held-out collision metrics of one anticipator (collision_metrics.collision_summary)."""

    n_bumps: int
    recall_at_1s: float | None
    median_lead_s: float | None
    false_alarms_per_min: float | None
    pr_auc_2s: float | None
    brier: float | None
    threshold: float | None
    learn_pr_auc_2s: float | None
    recall_at_1s_ci: tuple[float, float] | None = None

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Collision:
        ci = d.get("recall_at_1s_ci")
        return cls(**{**d, "recall_at_1s_ci": None if ci is None else tuple(ci)})


@dataclass(frozen=True)
class LearningCurve:
    """Held-out relative reduction after the first ``minutes`` of learning."""

    minutes: tuple[float, ...] = ()
    with_action: tuple[float | None, ...] = ()
    without_action: tuple[float | None, ...] = ()


@dataclass(frozen=True)
class StageTime:
    """How long a pipeline stage took, and whether it came from the cache."""

    name: str
    seconds: float
    reused: bool


@dataclass(frozen=True)
class RunResult:
    """Everything one pipeline run measured (see the module docstring).

    Examples
    --------
    >>> r = example_result()
    >>> r.metrics()["prediction"]["with_action"]["relative_reduction"]
    0.6
    >>> RunResult.from_dict(r.to_dict()) == r
    True
    """

    settings: RunSettings
    source: str
    rate_hz: float
    width: int
    height: int
    n_frames_learn: int
    n_frames_test: int
    flow_method: str
    alignment: Alignment
    horizon_frames: int
    with_action: Prediction
    without_action: Prediction
    naive_aepe: float | None
    collision: dict[str, Collision]
    main_anticipator: str
    flow_aepe_vs_ground_truth: float | None
    flow_ms_per_frame: float | None
    learn_predict_ms_per_step: float | None
    baselines: tuple[ModelRow, ...] = ()
    sweep: tuple[ModelRow, ...] = ()
    learning_curve: LearningCurve = field(default_factory=LearningCurve)
    stages: tuple[StageTime, ...] = ()
    wall_s: float | None = None
    bump_source: str | None = None
    flowahead_version: str = ""
    created: str = ""
    version: int = RESULT_VERSION

    @property
    def main(self) -> Collision:
        """The main anticipator's metrics."""
        return self.collision[self.main_anticipator]

    # ------------------------------------------------------------------ metrics.json
    def metrics(self) -> dict[str, Any]:
        """The metrics.json content (contract in docs/architecture.md)."""
        a = self.alignment
        per = {name: asdict(c) for name, c in self.collision.items()}
        main = per[self.main_anticipator]
        src = self.settings.source
        simulated = hasattr(src, "world_seed")
        paper = {r.key: r.scores for r in self.baselines if r.key.startswith("paper_")}
        return {
            "run": {
                "source": self.source,
                "simulated": simulated,
                "world_seed": src.world_seed if simulated else None,
                "rate_hz": self.rate_hz,
                "actuation_delay_s": src.actuation_delay_s if simulated else None,
                "minutes": self.settings.minutes,
                "test_minutes": self.settings.test_minutes,
            },
            "alignment": {
                "estimated_delay_frames": a.best_frames,
                "true_delay_frames": a.true_frames,
                "estimated_delay_s": a.best_frames / self.rate_hz,
                "true_delay_s": None if a.true_frames is None else a.true_frames / self.rate_hz,
                "curve": _curve(
                    a.candidates_frames,
                    a.log_likelihood if a.paper_log_likelihood is None else a.paper_log_likelihood,
                ),
                "robust_curve": _curve(a.candidates_frames, a.log_likelihood),
                "paper_estimated_delay_frames": a.paper_best_frames,
                "uncertainty_frames": a.uncertainty_frames,
                "segment_estimates": list(a.segment_estimates),
                "ambiguous": a.ambiguous,
                "verdict": a.verdict,
            },
            "prediction": {
                "horizon_frames": self.horizon_frames,
                "action_encoding": self.settings.model.action_encoding,
                "with_action": _prediction_entry(self.with_action),
                "without_action": _prediction_entry(self.without_action),
                "baselines": {r.key: _prediction_entry(r.scores) for r in self.baselines},
                "paper_configuration": {
                    side: _prediction_entry(paper[f"paper_{side}"])
                    for side in ("with_action", "without_action")
                }
                if {"paper_with_action", "paper_without_action"} <= set(paper)
                else None,
            },
            "collision": {k: main[k] for k in COLLISION_CONTRACT}
            | {
                "recall_at_1s_ci": main["recall_at_1s_ci"],
                "brier": main["brier"],
                "threshold": main["threshold"],
                "td": per.get("td"),
                "main": self.main_anticipator,
                "anticipators": per,
            },
            "flow": {
                "method": self.flow_method,
                "aepe_vs_ground_truth": self.flow_aepe_vs_ground_truth,
            },
            "timing": {
                "flow_ms_per_frame": self.flow_ms_per_frame,
                "learn_predict_ms_per_step": self.learn_predict_ms_per_step,
            },
        }

    # ------------------------------------------------------------------ JSON
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (``from_dict`` inverts it)."""
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["settings"] = self.settings.to_dict()
        for name in ("alignment", "with_action", "without_action", "learning_curve"):
            d[name] = asdict(d[name])
        d["collision"] = {k: asdict(v) for k, v in self.collision.items()}
        for name in ("baselines", "sweep", "stages"):
            d[name] = [asdict(r) for r in d[name]]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RunResult:
        """A RunResult from its JSON form; refuses other versions and missing fields."""
        version = d.get("version")
        if version != RESULT_VERSION:
            raise ResultsError(
                f"results version {version!r}; this flowahead reads version {RESULT_VERSION}"
                " (rebuild with `flowahead demo`)"
            )
        try:
            d = dict(d)
            d["settings"] = RunSettings.from_dict(d["settings"])
            d["alignment"] = Alignment.from_dict(d["alignment"])
            d["with_action"] = Prediction(**d["with_action"])
            d["without_action"] = Prediction(**d["without_action"])
            d["collision"] = {k: Collision.from_dict(v) for k, v in d["collision"].items()}
            for name in ("baselines", "sweep"):
                d[name] = tuple(
                    ModelRow(**{**r, "scores": Prediction(**r["scores"])}) for r in d[name]
                )
            d["stages"] = tuple(StageTime(**s) for s in d["stages"])
            c = d["learning_curve"]
            d["learning_curve"] = LearningCurve(**{k: tuple(v) for k, v in c.items()})
            return cls(**d)
        except (KeyError, TypeError) as exc:
            raise ResultsError(f"results are incomplete or malformed ({exc})") from None


def _curve(candidates: tuple[int, ...], values: tuple[float | None, ...]) -> list[dict[str, Any]]:
    return [
        {"delay_frames": d, "log_likelihood": v} for d, v in zip(candidates, values, strict=True)
    ]


def _prediction_entry(p: Prediction) -> dict[str, Any]:
    return asdict(p)


@dataclass(frozen=True)
class FigureData:
    """What the figures need besides RunResult and the arrays of results.npz.

    ``regions``: conditioning boxes in flow space (figures 1-2); ``conditional_horizons``:
    the horizons of figure 2; ``floor_rows``: the grid rows pooled as floor flow;
    ``frame_titles``: one per kept camera frame; ``topdown_images``: the simulator's maps.
    """

    regions: tuple[tuple[float, float, float, float], ...] = ()
    conditional_horizons: tuple[int, ...] = CONDITIONAL_HORIZONS
    floor_rows: int = FLOOR_ROWS
    frame_titles: tuple[str, ...] = ()
    topdown_images: tuple[dict[str, str], ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FigureData:
        d = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
        if "regions" in d:
            d["regions"] = tuple(tuple(r) for r in d["regions"])
        return cls(**d)


def example_result(reduction: float = 0.6, **changes: Any) -> RunResult:
    """A small, made-up RunResult (documentation examples and report tests)."""
    part = Prediction(0.8, 2.0, reduction, 1.2, 1.5, 80)
    hit = Collision(3, 0.67, 1.4, 0.5, 0.4, 0.1, 0.5, 0.45)
    base = RunResult(
        settings=RunSettings(),
        source="simulated room, world seed 0",
        rate_hz=15.0,
        width=320,
        height=240,
        n_frames_learn=9000,
        n_frames_test=2700,
        flow_method="dis",
        alignment=Alignment(
            tuple(range(10)), tuple(-((d - 6.0) ** 2) for d in range(10)), 6, 6.0, 9000
        ),
        horizon_frames=7,
        with_action=part,
        without_action=Prediction(1.6, 2.0, 0.2, 0.3, 0.4, 60),
        naive_aepe=2.0,
        collision={"credit": hit, "looming": hit},
        main_anticipator="looming",
        flow_aepe_vs_ground_truth=0.3,
        flow_ms_per_frame=2.0,
        learn_predict_ms_per_step=1.5,
        baselines=(
            ModelRow(
                "naive OF_{t+T} = OF_t", "naive", False, Prediction(2.0, 2.0, 0.0, 0.0, 0.0, None)
            ),
        ),
        learning_curve=LearningCurve((0.5, 1.0, 2.0), (0.1, 0.3, 0.5), (0.0, 0.1, 0.2)),
        stages=(StageTime("align", 12.5, False),),
    )
    return RunResult(**{**{f.name: getattr(base, f.name) for f in fields(base)}, **changes})


def save_run(
    run_dir: str | os.PathLike[str],
    result: RunResult,
    figures: FigureData,
    arrays: dict[str, np.ndarray],
) -> None:
    """Write results.npz, then results.json (RunResult + FigureData), each atomically.

    Both carry one new token, so that a pair torn by a process that died between the two
    writes (a new .npz beside the old .json) is refused when read, not mixed.
    """
    out = Path(run_dir)
    token = uuid.uuid4().hex
    save_npz(
        out / RESULTS_NPZ, **{k: np.asarray(v) for k, v in arrays.items()}, **{PAIR_KEY: token}
    )
    write_json(
        out / RESULTS_JSON,
        {"result": result.to_dict(), "figures": figures.to_dict(), PAIR_KEY: token},
    )


def load_run(
    run_dir: str | os.PathLike[str],
) -> tuple[RunResult, FigureData, dict[str, np.ndarray]]:
    """Read a run folder's results.json (RunResult, FigureData) and results.npz.

    Raises
    ------
    FlowaheadError
        When the folder or either file is missing, unreadable or of another version.
    """
    out = Path(run_dir)
    if not out.is_dir():
        raise FlowaheadError(f"run folder not found: {out}")
    for name in (RESULTS_JSON, RESULTS_NPZ):
        if not (out / name).is_file():
            raise FlowaheadError(f"{out}: no {name}; run `flowahead demo --out {out}` first")
    try:
        saved = read_json(out / RESULTS_JSON)
    except ValueError as exc:
        raise ResultsError(f"{out / RESULTS_JSON}: not valid JSON ({exc})") from None
    if not isinstance(saved, dict) or not isinstance(saved.get("result"), dict):
        raise ResultsError(f"{out / RESULTS_JSON}: not a flowahead results file")
    try:
        arrays = load_npz(out / RESULTS_NPZ)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ResultsError(f"{out / RESULTS_NPZ}: unreadable ({exc})") from None
    token = arrays.pop(PAIR_KEY, None)
    if PAIR_KEY in saved and (token is None or str(token) != saved[PAIR_KEY]):
        raise ResultsError(
            f"{out}: {RESULTS_JSON} and {RESULTS_NPZ} were written by different runs "
            "(one was interrupted); run it again"
        )
    result = RunResult.from_dict(saved["result"])
    return result, FigureData.from_dict(saved.get("figures", {})), arrays
