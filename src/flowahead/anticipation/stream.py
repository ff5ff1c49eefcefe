"""The stream bookkeeping every forecaster shares (FlowForecaster and the baselines).

A forecaster sees ticks (OF_t, A_t, V_t). It keeps the last T inputs in a ring buffer, so at
tick t the pair (X_{t-T}, Y_t) is complete and is learnt, and the input X_t gives the
prediction for t + T. The first ``warmup`` pairs are held back until the feature scaling
(features.FeatureScaler) is fitted on them; they are then learnt in order, so nothing is
lost, and predictions during the warm-up are the naive OF_{t+T} = OF_t.

NaN flow cells never reach a model: a pair with any non-finite number is not learnt, and an
input with NaN cells is predicted from its finite dimensions only (the mixture's marginal).

Subclasses implement the model in scaled units through the ``_model_*`` hooks.

A saved forecaster is one .npz: its own arrays, the scaling under "scaler/" and the
arrays of ``_model_state`` under "model/" (for the mixture forecasters, the mixture's
``IncrementalGMM.state_arrays``: "model/mean", "model/cov_0", ...). Files of format 1
held the mixture as the bytes of its own .npz ("model/mixture"); they are still read.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from collections import deque
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from flowahead.anticipation.features import (
    FeatureScaler,
    FeatureSpec,
    assemble_inputs,
    assemble_targets,
    horizon_pairs,
)
from flowahead.anticipation.forecast import Forecast, PredictiveMixture
from flowahead.errors import DataError, FlowaheadError, InputNotFoundError, InvalidParameterError
from flowahead.files import atomic_path
from flowahead.grid import DEFAULT_GRID, Grid

DEFAULT_WARMUP = 150  # pairs (10 s at 15 Hz) before the scaling is fixed
_FORMAT = 2  # 2: the model's arrays directly under "model/"; 1: a mixture nested as bytes
_READABLE_FORMATS = (1, 2)
_NESTED_MIXTURE = "model/mixture"  # format 1: the bytes of an IncrementalGMM .npz


class ModelFileError(FlowaheadError, ValueError):
    """A saved forecaster cannot be read."""


class StreamForecaster:
    """Base class: ring buffer, warm-up, scaling, batch helpers and persistence."""

    kind: ClassVar[str] = ""
    registry: ClassVar[dict[str, type[StreamForecaster]]] = {}
    #: Constructor options added after files were first saved, each with the value that
    #: predicts as the code did before it: a saved configuration without one reads as that.
    saved_before: ClassVar[dict[str, Any]] = {}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if cls.kind:
            StreamForecaster.registry[cls.kind] = cls

    def __init__(
        self,
        horizon: int,
        *,
        grid: Grid | tuple[int, int] = DEFAULT_GRID,
        action_encoding: str = "onehot",
        use_velocity: bool = True,
        target: str = "delta",
        warmup: int = DEFAULT_WARMUP,
    ) -> None:
        if int(horizon) != horizon or horizon < 1:
            raise InvalidParameterError(
                f"horizon must be a positive number of frames, got {horizon}"
            )
        if int(warmup) != warmup or warmup < 1:
            raise InvalidParameterError(f"warmup must be a positive number of pairs, got {warmup}")
        self.horizon = int(horizon)
        self.warmup = int(warmup)
        self.spec = FeatureSpec(tuple(grid), action_encoding, use_velocity, target)
        self.scaler = FeatureScaler(self.spec)
        self._ring: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=self.horizon)
        self._warm_x: list[np.ndarray] = []
        self._warm_y: list[np.ndarray] = []
        self.n_learnt_ = 0
        self.n_skipped_ = 0

    # ---------------------------------------------------------------- configuration
    def config(self) -> dict[str, Any]:
        """Constructor arguments (JSON-friendly); subclasses add theirs."""
        return {
            "horizon": self.horizon,
            "grid": list(self.spec.grid),
            "action_encoding": self.spec.action_encoding,
            "use_velocity": self.spec.use_velocity,
            "target": self.spec.target,
            "warmup": self.warmup,
        }

    @property
    def n_components(self) -> int:
        """Number of mixture components (0 for models without components)."""
        return 0

    def mass_share(self, mass: float = 0.9) -> float:
        """Share of the components that hold ``mass`` of the prior mass (the paper: fewer
        than 10-15% hold 90%); NaN for a model without components."""
        return float("nan")

    @property
    def ready(self) -> bool:
        """Whether the warm-up is over and the model predicts."""
        return self.scaler.fitted

    # ---------------------------------------------------------------- model hooks
    def _model_start(self, xs: np.ndarray, ys: np.ndarray) -> None:
        """Create the model once the scaling is known (xs, ys: scaled warm-up pairs)."""

    def _model_learn(self, x: np.ndarray, y: np.ndarray) -> None:
        raise NotImplementedError

    def _model_predict(self, xs: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """Scaled mean prediction of Y for rows xs given on input dims idx."""
        raise NotImplementedError

    def _model_predictive(
        self, x: np.ndarray, idx: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError

    def _model_log_predictive(self, xs: np.ndarray, ys: np.ndarray, idx: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _model_cdf(self, xs: np.ndarray, ys: np.ndarray, idx: np.ndarray) -> np.ndarray:
        """P(y_d <= ys_d | xs) per row and output dimension, scaled units, (n, dy)."""
        raise NotImplementedError

    def _model_activations(self, x: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros(0), np.zeros(0, dtype=np.int64)

    def _model_state(self) -> dict[str, np.ndarray]:
        return {}

    def _model_load_state(self, state: dict[str, np.ndarray]) -> None:
        """Restore what _model_state saved (called after _model_start where it ran)."""

    # ---------------------------------------------------------------- learning
    def _learn_raw(self, x: np.ndarray, y: np.ndarray) -> None:
        if not (np.isfinite(x).all() and np.isfinite(y).all()):
            self.n_skipped_ += 1
            return
        if not self.ready:
            self._warm_x.append(x)
            self._warm_y.append(y)
            if len(self._warm_x) >= self.warmup:
                self._end_warmup()
            return
        self._model_learn(self.scaler.transform_x(x), self.scaler.transform_y(y))
        self.n_learnt_ += 1

    def _end_warmup(self) -> None:
        wx, wy = np.array(self._warm_x), np.array(self._warm_y)
        self._warm_x, self._warm_y = [], []
        self.scaler.fit(wx, wy)
        xs, ys = self.scaler.transform_x(wx), self.scaler.transform_y(wy)
        self._model_start(xs, ys)
        for x, y in zip(xs, ys, strict=True):
            self._model_learn(x, y)
        self.n_learnt_ += len(xs)

    def partial_fit(self, X: np.ndarray, Y: np.ndarray) -> StreamForecaster:
        """Learn raw pairs (rows of X from assemble_inputs, Y from assemble_targets) in order."""
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        Y = np.atleast_2d(np.asarray(Y, dtype=np.float64))
        if X.shape != (Y.shape[0], self.spec.input_dim) or Y.shape[1] != self.spec.output_dim:
            raise DataError(
                f"pairs must be X (n, {self.spec.input_dim}) and Y (n, {self.spec.output_dim}), "
                f"got {X.shape} and {Y.shape}"
            )
        for x, y in zip(X, Y, strict=True):
            self._learn_raw(x, y)
        return self

    def pairs(
        self,
        flow: np.ndarray,
        action: np.ndarray,
        velocity: np.ndarray,
        command: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """All (X_{t-T}, Y_t) pairs of a stream for this forecaster's features and horizon."""
        return horizon_pairs(flow, action, velocity, command, self.horizon, self.spec)

    def learn_one(
        self,
        flow_then: np.ndarray,
        action_then: int,
        velocity_then: Any,
        flow_now: np.ndarray,
        *,
        command_then: Any = None,
    ) -> None:
        """Learn one explicit pair: the input at t - T and the flow observed at t."""
        x = assemble_inputs(flow_then, action_then, velocity_then, command_then, self.spec)[0]
        self._learn_raw(x, assemble_targets(flow_then, flow_now, self.spec)[0])

    # ---------------------------------------------------------------- prediction
    def _split(self, X: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """Group rows by their pattern of finite input dims: (rows, dims)."""
        finite = np.isfinite(X)
        if finite.all():
            return [(np.arange(X.shape[0]), np.arange(X.shape[1]))]
        patterns, inverse = np.unique(finite, axis=0, return_inverse=True)
        return [
            (np.flatnonzero(inverse.ravel() == i), np.flatnonzero(p))
            for i, p in enumerate(patterns)
        ]

    def _future(self, X: np.ndarray, y_raw: np.ndarray) -> np.ndarray:
        base = X[:, : self.spec.n_flow] if self.spec.target == "delta" else 0.0
        return base + y_raw

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Predicted future flow for raw input rows: (n, rows, cols, 2)."""
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        rows, cols = self.spec.grid
        if not self.ready:
            return X[:, : self.spec.n_flow].reshape(-1, rows, cols, 2).copy()
        xs = self.scaler.transform_x(X)
        ys = np.full((X.shape[0], self.spec.output_dim), np.nan)
        for sel, idx in self._split(X):
            if idx.size:
                ys[sel] = self._model_predict(xs[np.ix_(sel, idx)], idx)
        out = self._future(X, self.scaler.inverse_y(ys))
        if self.spec.target == "delta":  # an unknown current cell stays unknown
            out = np.where(np.isfinite(X[:, : self.spec.n_flow]), out, np.nan)
        return out.reshape(-1, rows, cols, 2)

    def log_likelihood(self, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        """log p(Y | X) per raw pair in flow units (equal to log p(OF_{t+T} | X)).

        NaN where the pair has non-finite numbers or the model is still warming up.
        """
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        Y = np.atleast_2d(np.asarray(Y, dtype=np.float64))
        out = np.full(X.shape[0], np.nan)
        ok = np.isfinite(X).all(axis=1) & np.isfinite(Y).all(axis=1)
        if not self.ready or not ok.any():
            return out
        xs = self.scaler.transform_x(X[ok])
        ys = self.scaler.transform_y(Y[ok])
        idx = np.arange(self.spec.input_dim)
        out[ok] = self._model_log_predictive(xs, ys, idx) + self.scaler.y_log_jacobian()
        return out

    def predictive_cdf(self, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
        """The predictive CDF of each output number at its observed value, (n, output_dim).

        P(Y_d <= y_d | X) under the model's predictive density, one dimension at a time (the
        probability integral transform). On held-out pairs of a calibrated model it is
        uniform; the share within [0.05, 0.95] is the coverage of the 90% central predictive
        intervals (prediction_metrics.interval_coverage). NaN rows where the pair has
        non-finite numbers or the model is still warming up.
        """
        X = np.atleast_2d(np.asarray(X, dtype=np.float64))
        Y = np.atleast_2d(np.asarray(Y, dtype=np.float64))
        out = np.full(Y.shape, np.nan)
        ok = np.isfinite(X).all(axis=1) & np.isfinite(Y).all(axis=1)
        if not self.ready or not ok.any():
            return out
        xs = self.scaler.transform_x(X[ok])
        ys = self.scaler.transform_y(Y[ok])
        out[ok] = self._model_cdf(xs, ys, np.arange(self.spec.input_dim))
        return out

    def _forecast(self, x: np.ndarray) -> Forecast:
        rows, cols = self.spec.grid
        mean = self.predict(x[None])[0]
        if not self.ready:
            return Forecast(
                mean,
                np.zeros(0),
                np.zeros(0, dtype=np.int64),
                self.horizon,
                lambda: self._naive_predictive(x),
            )
        ((_, idx),) = self._split(x[None])
        xs = self.scaler.transform_x(x)[idx]
        if idx.size:
            p, ids = self._model_activations(xs, idx)
        else:  # nothing known about this tick
            p, ids = np.zeros(0), np.zeros(0, dtype=np.int64)
        return Forecast(mean, p, ids, self.horizon, lambda: self._predictive(x, xs, idx))

    def _naive_predictive(self, x: np.ndarray) -> PredictiveMixture:
        """During the warm-up: N(OF_t, second moment of the changes buffered so far)."""
        n = self.spec.n_flow
        changes = np.array(self._warm_y).reshape(-1, n)
        if self.spec.target == "absolute":
            changes = changes - np.array(self._warm_x).reshape(-1, self.spec.input_dim)[:, :n]
        if changes.shape[0] < 2:  # nothing to fit yet
            cov = np.full((n, n), np.nan)
        else:
            cov = changes.T @ changes / changes.shape[0]
            cov += 1e-6 * max(np.trace(cov) / n, 1e-12) * np.eye(n)
        return PredictiveMixture(np.ones(1), x[None, :n].copy(), cov[None])

    def _predictive(self, x: np.ndarray, xs: np.ndarray, idx: np.ndarray) -> PredictiveMixture:
        w, mu, cov = self._model_predictive(xs, idx)
        s = self.scaler.y_scale_
        means = self.scaler.inverse_y(mu)
        if self.spec.target == "delta":
            means = means + np.nan_to_num(x[: self.spec.n_flow])
        return PredictiveMixture(
            np.asarray(w), means, np.asarray(cov) * np.outer(s, s), dof=self._predictive_dof()
        )

    def _predictive_dof(self) -> float:
        """Degrees of freedom of the predictive components (inf: Gaussian)."""
        return float("inf")

    def predict_one(
        self, flow: np.ndarray, action: int, velocity: Any, command: Any = None
    ) -> Forecast:
        """The forecast of OF_{t+T} from the tick (OF_t, A_t, V_t), without learning."""
        return self._forecast(assemble_inputs(flow, action, velocity, command, self.spec)[0])

    def break_stream(self) -> None:
        """A pause in the stream: forget the last T ticks, so that no pair spans it (what was
        learnt is kept)."""
        self._ring.clear()

    def step(self, flow: np.ndarray, action: int, velocity: Any, command: Any = None) -> Forecast:
        """Live use: learn the pair completed at this tick, then forecast t + T.

        Parameters
        ----------
        flow : (rows, cols, 2)
            OF_t, pixels per frame (NaN cells allowed).
        action : int
            A_t (index into ACTION_NAMES, -1 for a continuous command).
        velocity : (2,)
            Measured (v, w) at t.
        command : (2,), optional
            Commanded (v, w); needed for continuous commands.
        """
        x = assemble_inputs(flow, action, velocity, command, self.spec)[0]
        f = x[: self.spec.n_flow]
        if len(self._ring) == self.horizon:
            x_then, f_then = self._ring[0]
            self._learn_raw(x_then, assemble_targets(f_then, f, self.spec)[0])
        self._ring.append((x, f))
        return self._forecast(x)

    # ---------------------------------------------------------------- persistence
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the whole state (model, scaling, buffers) to one .npz file, atomically."""
        arrays: dict[str, np.ndarray] = {
            "format": np.array(_FORMAT),
            "kind": np.array(self.kind),
            "config": np.array(json.dumps(self.config())),
            "counters": np.array([self.n_learnt_, self.n_skipped_], dtype=np.int64),
            "warm_x": np.array(self._warm_x).reshape(-1, self.spec.input_dim),
            "warm_y": np.array(self._warm_y).reshape(-1, self.spec.output_dim),
            "ring_x": np.array([r[0] for r in self._ring]).reshape(-1, self.spec.input_dim),
            "ring_f": np.array([r[1] for r in self._ring]).reshape(-1, self.spec.n_flow),
        }
        arrays.update({f"scaler/{k}": v for k, v in self.scaler.to_dict().items()})
        if self.ready:
            arrays.update({f"model/{k}": v for k, v in self._model_state().items()})
        path = Path(path)
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> StreamForecaster:
        """Read a forecaster written by save(); learning resumes exactly where it stopped."""
        path = Path(path)
        if not path.exists():
            raise InputNotFoundError(f"model not found: {path}")
        try:
            with np.load(path, allow_pickle=False) as npz:
                data = {k: npz[k] for k in npz.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            # numpy reads a file that is no .npz as a pickle, which it refuses to load
            why = "not an .npz file" if "pickle" in str(exc) else str(exc) or type(exc).__name__
            raise ModelFileError(f"{path}: not a flowahead model ({why})") from None
        if "kind" not in data or int(data.get("format", -1)) not in _READABLE_FORMATS:
            raise ModelFileError(f"{path}: not a flowahead model (or unknown format version)")
        if _NESTED_MIXTURE in data:
            data.update(_unnest(data.pop(_NESTED_MIXTURE), path))
        kind = str(data["kind"])
        klass = StreamForecaster.registry.get(kind)
        if klass is None or not issubclass(klass, cls):
            raise ModelFileError(f"{path}: holds a {kind!r} model, not a {cls.__name__}")
        self = klass(**{**klass.saved_before, **json.loads(str(data["config"]))})
        self.n_learnt_, self.n_skipped_ = (int(v) for v in data["counters"])
        self._warm_x, self._warm_y = list(data["warm_x"]), list(data["warm_y"])
        self._ring.extend(zip(data["ring_x"], data["ring_f"], strict=True))
        scaler = {k.split("/", 1)[1]: v for k, v in data.items() if k.startswith("scaler/")}
        self.scaler = FeatureScaler.from_dict(self.spec, scaler)
        if self.ready:
            state = {k.split("/", 1)[1]: v for k, v in data.items() if k.startswith("model/")}
            try:
                self._model_load_state(state)
            except KeyError as exc:
                raise ModelFileError(f"{path}: missing array 'model/{exc.args[0]}'") from None
            except ValueError as exc:
                raise ModelFileError(f"{path}: in the 'model/' arrays: {exc}") from None
        return self


def _unnest(blob: np.ndarray, path: Path) -> dict[str, np.ndarray]:
    """The arrays of the .npz whose bytes a format-1 file held, as "model/" entries."""
    try:
        with np.load(io.BytesIO(np.asarray(blob, np.uint8).tobytes()), allow_pickle=False) as npz:
            return {f"model/{k}": npz[k] for k in npz.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ModelFileError(f"{path}: damaged array '{_NESTED_MIXTURE}' ({exc})") from None
