"""Collision anticipation from looming: the expansion rate of the flow (beyond the paper).

A camera translating forward at speed v toward a surface at depth Z sees the image expand:
the horizontal flow grows along the row as du/dx = v / Z per second (a fronto-parallel
surface; rotation adds a near-constant u, which the slope ignores). Its inverse is the time
to contact tau = Z / v. From the coarse flow grid the least-squares slope of u over the
cells' column centres (pixels from the principal point) gives du/dx per row, and the slope
of v over the row centres gives dv/dy per column.

:class:`LoomingAnticipator` learns online, by logistic regression with AdaGrad steps,
P(a bump onset within the next ``horizon_s``) from a small vector of looming features
(expansion per row and column smoothed over 3 ticks, the largest over the upper rows, its
trend and bins of it, forward speed and turn rate). Two optional additions tie it to the
learnt model: the expansion of the *forecast* flow (what the flow forecaster expects T
ticks ahead given the action now: the paper's sensory anticipation, which sees an approach
before the flow of now does), and one weight per mixture component (activation-weighted).
Labels are known only later: a released tick becomes a positive when a bump onset follows
within the horizon, a negative once the horizon has passed without one. Ticks with the
bumper pressed, and released ticks within a contact (between the flickers of one
collision), are neither learnt nor counted, as in the other anticipators.
"""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING, Any

import numpy as np

from flowahead.anticipation.anticipator import Anticipator, StreamSpec, needs_forecast
from flowahead.anticipation.collision import is_bump_onset
from flowahead.anticipation.component_table import ComponentTable, active_components
from flowahead.errors import DataError, InvalidParameterError
from flowahead.grid import Grid

if TYPE_CHECKING:
    from flowahead.anticipation.forecast import Forecast

#: Bin edges (1/s) of the largest upper-row expansion: floor and far walls sit below 0.2,
#: an obstacle half a metre ahead at 0.3 m/s near 0.6.
EXPANSION_BINS = (0.1, 0.2, 0.3, 0.45, 0.6, 0.8)


def cell_offsets(
    grid: Grid, width: int, height: int, cx: float, cy: float
) -> tuple[np.ndarray, np.ndarray]:
    """Pixel offsets from the principal point of the grid cells' column and row centres.

    Returns
    -------
    x : (cols,) float
        Column centres minus cx (pixels, pixel centres at integers).
    y : (rows,) float
        Row centres minus cy.
    """
    xs, ys = Grid.of(grid).cell_centres(width, height)
    return xs - cx, ys - cy


def _slopes(values: np.ndarray, coords: np.ndarray) -> np.ndarray:
    """Least-squares slope of each row of ``values`` over ``coords`` (NaN cells skipped).

    Rows with fewer than 3 finite cells get 0 (no evidence of expansion).
    """
    ok = np.isfinite(values)
    n = ok.sum(axis=1)
    c = np.where(ok, coords, 0.0)
    c_mean = c.sum(axis=1, keepdims=True) / np.maximum(n, 1)[:, None]
    v_mean = np.where(ok, values, 0.0).sum(axis=1, keepdims=True) / np.maximum(n, 1)[:, None]
    dc = np.where(ok, coords - c_mean, 0.0)
    dv = np.where(ok, values - v_mean, 0.0)
    var = (dc * dc).sum(axis=1)
    slope = np.divide((dc * dv).sum(axis=1), var, out=np.zeros_like(var), where=var > 0)
    return np.where(n >= 3, slope, 0.0)


def expansion_rates(
    flow: np.ndarray, x_centres: np.ndarray, y_centres: np.ndarray, rate_hz: float
) -> tuple[np.ndarray, np.ndarray]:
    """Expansion rates of one flow grid, per second.

    Parameters
    ----------
    flow : (rows, cols, 2) float
        Grid flow in pixels per frame (u, v); NaN cells are skipped.
    x_centres, y_centres : (cols,), (rows,) float
        Cell centres in pixels from the principal point (see :func:`cell_offsets`).
    rate_hz : float
        Frame rate, turning per-frame slopes into per-second rates.

    Returns
    -------
    du_dx : (rows,) float
        Horizontal expansion per row (1/s); v / Z for a surface at depth Z.
    dv_dy : (cols,) float
        Vertical expansion per column (1/s).
    """
    f = np.asarray(flow, dtype=np.float64)
    rows, cols = len(y_centres), len(x_centres)
    if f.shape != (rows, cols, 2):
        raise DataError(f"flow grid must have shape ({rows}, {cols}, 2), got {f.shape}")
    du_dx = _slopes(f[..., 0], np.broadcast_to(x_centres, (rows, cols)))
    dv_dy = _slopes(f[..., 1].T, np.broadcast_to(y_centres, (cols, rows)))
    return du_dx * rate_hz, dv_dy * rate_hz


def time_to_contact(expansion: np.ndarray, max_s: float = np.inf) -> np.ndarray:
    """tau = 1 / expansion in seconds; no expansion (<= 0) or slower than max_s gives max_s."""
    e = np.asarray(expansion, dtype=np.float64)
    tau = np.divide(1.0, e, out=np.full_like(e, np.inf), where=e > 0)
    return np.minimum(tau, max_s)


class LoomingFeatures:
    """Per-tick looming feature vector from the flow grid and the wheel velocity.

    Keeps the last few ticks' expansion rates (for smoothing and trend); call
    :meth:`reset` before a new recording.

    Parameters
    ----------
    grid : (rows, cols)
        Flow grid shape.
    width, height : int
        Image size in pixels.
    cx, cy : float
        Principal point in pixels.
    rate_hz : float
        Frame rate.
    smooth_frames : int
        Ticks averaged into the smoothed expansion (default 3); the trend is the change of
        the smoothed upper-row maximum over as many ticks.
    use_forecast : bool
        Also describe the forecast flow grid given to :meth:`step`: its expansion per row
        and column and the largest over the upper rows.
    """

    def __init__(
        self,
        grid: tuple[int, int],
        width: int,
        height: int,
        cx: float,
        cy: float,
        rate_hz: float,
        smooth_frames: int = 3,
        use_forecast: bool = False,
    ) -> None:
        if rate_hz <= 0:
            raise InvalidParameterError(f"rate_hz must be positive, got {rate_hz}")
        if smooth_frames < 1:
            raise InvalidParameterError(f"smooth_frames must be at least 1, got {smooth_frames}")
        self.grid = Grid.of(grid)
        self.rate_hz = float(rate_hz)
        self.smooth_frames = int(smooth_frames)
        self.use_forecast = bool(use_forecast)
        self._x, self._y = cell_offsets(self.grid, width, height, cx, cy)
        self._upper_rows = max(1, self.grid[0] // 2)
        self.reset()

    @property
    def n_features(self) -> int:
        """Length of the feature vector."""
        forecast = sum(self.grid) + 1 if self.use_forecast else 0
        return sum(self.grid) + 4 + len(EXPANSION_BINS) + 1 + forecast

    def reset(self) -> None:
        """Forget the history (a new recording starts)."""
        self._raw: deque[np.ndarray] = deque(maxlen=self.smooth_frames)
        self._upper: deque[float] = deque(maxlen=self.smooth_frames + 1)

    def step(
        self, flow: np.ndarray, velocity: np.ndarray, forecast: np.ndarray | None = None
    ) -> np.ndarray:
        """Features of this tick (advances the history).

        Layout: smoothed du/dx per row, smoothed dv/dy per column, the largest smoothed
        du/dx over the upper rows, its trend, forward speed, |turn rate|, one-hot bin of
        the upper maximum (:data:`EXPANSION_BINS`); with ``use_forecast`` then du/dx per
        row, dv/dy per column and the upper-row maximum of ``forecast`` (the grid flow
        forecast for a later tick; NaN cells are skipped, an all-NaN one gives zeros).

        Raises
        ------
        ValueError
            If ``use_forecast`` is set and ``forecast`` is not given, or a grid has the
            wrong shape.
        """
        du_dx, dv_dy = expansion_rates(flow, self._x, self._y, self.rate_hz)
        self._raw.append(np.concatenate([du_dx, dv_dy]))
        smooth = np.mean(self._raw, axis=0)
        upper = float(smooth[: self._upper_rows].max())
        self._upper.append(upper)
        trend = upper - self._upper[0]
        vel = np.asarray(velocity, dtype=np.float64).ravel()
        bins = np.zeros(len(EXPANSION_BINS) + 1)
        bins[int(np.searchsorted(EXPANSION_BINS, upper))] = 1.0
        vel = np.nan_to_num(vel)  # no wheel odometry: speed and turn rate read as unknown 0
        speed = float(vel[0]) if vel.size else 0.0
        turn = abs(float(vel[1])) if vel.size > 1 else 0.0
        parts = [smooth, [upper, trend, speed, turn], bins]
        if self.use_forecast:
            if forecast is None:
                raise DataError("use_forecast=True needs the forecast flow grid")
            ahead_du, ahead_dv = expansion_rates(forecast, self._x, self._y, self.rate_hz)
            parts += [ahead_du, ahead_dv, [ahead_du[: self._upper_rows].max()]]
        return np.concatenate(parts)


class LoomingAnticipator(Anticipator):
    """Online logistic collision signal from looming features (the ``"looming"`` anticipator).

    The features are those of the flow now and, with ``use_forecast``, of the forecast flow
    (``forecast.mean``); with ``use_components`` also the forecast's component activations.

    Parameters
    ----------
    features : LoomingFeatures
        The feature extractor (camera, grid and rate of the stream).
    horizon_frames : int
        A tick is a positive when a bump onset follows within this many ticks (default 30
        = 2 s at 15 Hz, the horizon pr_auc_2s scores).
    learning_rate : float
        AdaGrad step size.
    l2 : float
        L2 penalty on the weights (not the bias).
    use_components : bool
        Add one weight per mixture component, applied to its activation (the combination
        of looming with the paper's component activations).
    min_activation : float
        Components below this activation are ignored.
    threshold : float
        Alarm when the signal reaches it.
    min_gap_frames : int
        Released ticks needed before a press counts as a new bump (default 15 = 1 s).

    Attributes
    ----------
    coef_ : (n_features,) float
        Weights of the standardised looming features.
    intercept_ : float
    n_bumps_ : int
    signal_ : float
        The last signal returned by update().

    Examples
    --------
    >>> spec = StreamSpec.of(15.0, Grid(4, 5), 320, 240)
    >>> looming = LoomingAnticipator.for_stream(spec, use_forecast=False)
    >>> flow = np.zeros((4, 5, 2))
    >>> [looming.update(flow, 1, np.array([0.3, 0.0]), bump=False) for _ in range(2)]
    [0.5, 0.5]
    """

    name = "looming"
    #: What :meth:`for_recording` describes each tick with.
    features_class: type[LoomingFeatures] = LoomingFeatures

    def __init__(
        self,
        features: LoomingFeatures,
        horizon_frames: int = 30,
        *,
        learning_rate: float = 0.05,
        l2: float = 1e-4,
        use_components: bool = False,
        min_activation: float = 0.01,
        threshold: float = 0.5,
        min_gap_frames: int = 15,
    ) -> None:
        if horizon_frames < 1:
            raise InvalidParameterError(f"horizon_frames must be at least 1, got {horizon_frames}")
        if learning_rate <= 0:
            raise InvalidParameterError(f"learning_rate must be positive, got {learning_rate}")
        if l2 < 0:
            raise InvalidParameterError(f"l2 must be at least 0, got {l2}")
        if min_gap_frames < 0:
            raise InvalidParameterError(f"min_gap_frames must be at least 0, got {min_gap_frames}")
        self.features = features
        self.horizon_frames = int(horizon_frames)
        self.learning_rate = float(learning_rate)
        self.l2 = float(l2)
        self.use_components = bool(use_components)
        self.min_activation = float(min_activation)
        self.threshold = float(threshold)
        self.min_gap_frames = int(min_gap_frames)
        d = features.n_features
        self.coef_ = np.zeros(d)
        self.intercept_ = 0.0
        self._g2 = np.full(d + 1, 1e-8)  # AdaGrad accumulators (weights, bias)
        # Running mean and variance of the features (Welford) for standardisation
        self._n, self._mean, self._m2 = 0, np.zeros(d), np.zeros(d)
        self._table = ComponentTable(("weight", "g2"))
        # Released ticks whose label is not known yet: (raw features, slots, activations)
        self._pending: deque[tuple[np.ndarray, np.ndarray, np.ndarray]] = deque()
        self._released: int | None = None
        self.n_bumps_ = 0
        self.signal_ = 0.0

    @classmethod
    def for_recording(
        cls,
        grid: tuple[int, int],
        width: int,
        height: int,
        cx: float,
        cy: float,
        rate_hz: float,
        *,
        horizon_s: float = 2.0,
        min_gap_s: float = 1.0,
        use_forecast: bool = False,
        **options: float,
    ) -> LoomingAnticipator:
        """An anticipator for a stream's camera and grid, time scales in seconds.

        ``use_forecast``: the features include the forecast flow's expansion (then every
        update() and signal() needs ``forecast``); other options go to the constructor.
        """
        feats = cls.features_class(grid, width, height, cx, cy, rate_hz, use_forecast=use_forecast)
        return cls(
            feats,
            horizon_frames=max(1, int(round(horizon_s * rate_hz))),
            min_gap_frames=int(round(min_gap_s * rate_hz)),
            **options,
        )

    @classmethod
    def for_stream(
        cls, spec: StreamSpec, *, use_forecast: bool = True, **options: Any
    ) -> LoomingAnticipator:
        """:meth:`for_recording` for a stream; by default it reads the forecast flow too."""
        cam = spec.camera
        return cls.for_recording(
            spec.grid,
            spec.width,
            spec.height,
            cam.cx,
            cam.cy,
            spec.rate_hz,
            use_forecast=use_forecast,
            **options,
        )

    def reset(self) -> None:
        """A new recording: no smoothing across runs (what was learnt is kept)."""
        self.features.reset()

    def censor(self) -> None:
        """An intervention hid the outcome: the ticks still waiting for their label are
        dropped (neither positives nor negatives), and no smoothing spans it."""
        self.reset()
        self._pending.clear()

    def _standardise(self, x: np.ndarray) -> np.ndarray:
        if self._n < 2:
            return np.zeros_like(x)
        sd = np.sqrt(self._m2 / (self._n - 1))
        return np.divide(x - self._mean, sd, out=np.zeros_like(x), where=sd > 1e-9)

    def _components(
        self, activations: np.ndarray | None, component_ids: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        if not self.use_components:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        if activations is None or component_ids is None:
            raise DataError("use_components=True needs activations and component_ids")
        ids, p = active_components(activations, component_ids, self.min_activation)
        return self._table.slots(ids), p

    def _logit(self, z: np.ndarray, slots: np.ndarray, p: np.ndarray) -> float:
        comp = float(p @ self._table.column("weight")[slots]) if slots.size else 0.0
        return float(z @ self.coef_) + self.intercept_ + comp

    def _predict(self, x: np.ndarray, slots: np.ndarray, p: np.ndarray) -> float:
        logit = np.clip(self._logit(self._standardise(x), slots, p), -30.0, 30.0)
        return float(1.0 / (1.0 + np.exp(-logit)))

    def _learn(self, x: np.ndarray, slots: np.ndarray, p: np.ndarray, label: float) -> None:
        z = self._standardise(x)
        err = self._predict(x, slots, p) - label  # d(log loss)/d(logit)
        grad = np.append(err * z + self.l2 * self.coef_, err)
        self._g2 += grad * grad
        step = self.learning_rate * grad / np.sqrt(self._g2)
        self.coef_ -= step[:-1]
        self.intercept_ -= float(step[-1])
        if slots.size:
            w, g2 = self._table.column("weight"), self._table.column("g2")
            gc = err * p + self.l2 * w[slots]
            np.add.at(g2, slots, gc * gc)
            w[slots] -= self.learning_rate * gc / np.sqrt(g2[slots])

    def _inputs(
        self, forecast: Forecast | None
    ) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]:
        """(activations, component_ids, forecast mean) as far as the features read them."""
        if not (self.use_components or self.features.use_forecast):
            return None, None, None
        f = needs_forecast(forecast, "LoomingAnticipator (use_forecast / use_components)")
        return f.activations, f.component_ids, f.mean

    def update(self, flow, action, velocity, bump, forecast=None) -> float:
        """The tick interface: :meth:`update_arrays` with what it reads of ``forecast``."""
        activations, ids, mean = self._inputs(forecast)
        return self.update_arrays(flow, velocity, bool(bump), activations, ids, mean)

    def signal(self, flow, action, velocity, forecast=None) -> float:
        """The tick interface without learning: :meth:`signal_arrays`."""
        activations, ids, mean = self._inputs(forecast)
        return self.signal_arrays(flow, velocity, activations, ids, mean)

    def signal_arrays(
        self,
        flow: np.ndarray,
        velocity: np.ndarray,
        activations: np.ndarray | None = None,
        component_ids: np.ndarray | None = None,
        forecast: np.ndarray | None = None,
    ) -> float:
        """Signal of this tick without learning (advances the feature history only)."""
        x = self.features.step(flow, velocity, forecast)
        slots, p = self._components(activations, component_ids)
        return self._predict(x, slots, p)

    def update_arrays(
        self,
        flow: np.ndarray,
        velocity: np.ndarray,
        bump: bool,
        activations: np.ndarray | None = None,
        component_ids: np.ndarray | None = None,
        forecast: np.ndarray | None = None,
    ) -> float:
        """Signal for this tick (from what was learnt before it), then learn what is known.

        Parameters
        ----------
        flow : (rows, cols, 2) float
            Grid flow of this tick in pixels per frame.
        velocity : (2,) float
            Wheel velocity (forward m/s, turn rad/s).
        bump : bool
            Whether a bumper is pressed at this tick.
        activations, component_ids : (K,) arrays, optional
            p(j | x_t) and stable ids of the mixture's components (needed with
            ``use_components``).
        forecast : (rows, cols, 2) float, optional
            The flow forecast at this tick for a later one, e.g. FlowForecaster.step(...)
            .mean (needed when the features ``use_forecast``).

        Returns
        -------
        float
            P(bump onset within the horizon) in [0, 1].
        """
        x = self.features.step(flow, velocity, forecast)
        slots, p = self._components(activations, component_ids)
        self.signal_ = self._predict(x, slots, p)
        if bump:
            if is_bump_onset(self._released, self.min_gap_frames):
                self.n_bumps_ += 1
                for item in self._pending:
                    self._learn(*item, label=1.0)
            # After a flicker press the pending ticks lie within the contact: dropped.
            self._pending.clear()
            self._released = 0
            return self.signal_
        self._n += 1
        delta = x - self._mean
        self._mean += delta / self._n
        self._m2 += delta * (x - self._mean)
        self._pending.append((x, slots, p))
        if len(self._pending) > self.horizon_frames:  # the horizon passed without a bump
            self._learn(*self._pending.popleft(), label=0.0)
        if self._released is not None:
            self._released += 1
        return self.signal_
