"""The live session: one call per camera frame, the forecast and the danger signals back.

A robot program (or the simulated robot of ``flowahead live``) calls :meth:`Session.step`
with the camera image, the command it sends now, the measured velocity and the bumper.
The session turns the image into grid flow (``vision.GridFlowExtractor``), lets the flow
forecaster learn the pair completed at this tick and forecast T ahead, and feeds every
collision anticipator the same tick, exactly as the evaluation engine does along a
Recording (``evaluation.protocols.run_stream``; tests/live check that both give the same
forecasts and signals).

Everything is learnt online from the first frame: the forecaster, the anticipators, each
anticipator's alarm threshold (the lowest with at most ``max_false_alarms_per_min`` false
alarms per minute on the last ``threshold_window_s`` seconds, ``collision_metrics.
choose_threshold``, chosen again every ``rethreshold_s`` seconds once that window holds
``min_bumps`` bumps) and, with ``main="auto"``, the main anticipator (the highest PR-AUC
before the first intervention, as the pipeline chooses it on its learning run). Until then
only the time-to-contact anticipator (``ttc``, whose ranking of ticks is the physics' from
the first tick) has a threshold: it alarms when the
expansion it reads says contact within ``prior_time_to_contact_s`` seconds, and with
``main="auto"`` it is the main anticipator; the others raise no alarm.

When something acts on an alarm (the guard stops the robot) the outcome of the ticks just
before it is never observed: :meth:`Session.censor` drops those ticks from what the
anticipators still had to label and masks the stretch out of the threshold choice, so an
avoided bump is neither learnt as "safe" nor counted as a false alarm.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from flowahead.anticipation.anticipator import ANTICIPATOR_NAMES, StreamSpec, make_anticipator
from flowahead.anticipation.forecast import Forecast
from flowahead.anticipation.forecaster import FlowForecaster
from flowahead.anticipation.stream import StreamForecaster
from flowahead.camera import Intrinsics
from flowahead.errors import DataError, InvalidParameterError
from flowahead.evaluation.collision_metrics import (
    best_by_pr_auc,
    bump_onsets,
    choose_threshold,
    pr_auc,
    rose_outside_contact,
)
from flowahead.grid import DEFAULT_GRID, Grid
from flowahead.io.actions import action_from_command

if TYPE_CHECKING:
    from flowahead.live.viz import RerunLog

#: Seconds after an intervention during which the outcome is unknown (the anticipators'
#: label horizon is 2 s, the false-alarm look-ahead 3 s).
CENSOR_S = 3.0
#: Thresholds are not chosen again on a window more censored than this.
MAX_HIDDEN_SHARE = 0.5
#: Until thresholds are learnt, ttc alarms at this time to contact (seconds): 0.45 m ahead
#: at the simulated robot's 0.3 m/s, more than its 0.4 s delay and a stop need (checked on
#: tuning worlds 5 and 8 with the guard: README, "Guard benchmark").
PRIOR_TIME_TO_CONTACT_S = 1.5


@dataclass(frozen=True)
class Tick:
    """What one :meth:`Session.step` returns.

    Attributes
    ----------
    frame : int
        Index of the tick since the session started.
    time : float
        Seconds (the caller's clock, or frame / rate).
    flow : (rows, cols, 2) float
        Observed grid flow OF_t in pixels per frame (NaN at the first frame).
    forecast : Forecast
        The forecast of OF_{t+T} given the command (``forecast.mean``, its predictive
        mixture, the component activations).
    danger : dict of str to float
        Each anticipator's signal in [0, 1].
    thresholds : dict of str to float
        Each anticipator's alarm threshold (inf while not yet learnt; ttc's prior then).
    main : str
        The main anticipator's name.
    n_components : int
        Mixture components after this tick.
    """

    frame: int
    time: float
    flow: np.ndarray
    forecast: Forecast
    danger: dict[str, float]
    thresholds: dict[str, float]
    main: str
    n_components: int

    @property
    def alarm(self) -> bool:
        """Whether the main anticipator's signal reached its threshold."""
        return self.danger[self.main] >= self.thresholds[self.main]


@dataclass
class _History:
    """Per-tick signals and bumps so far (what thresholds and the main choice read)."""

    bump: list[bool] = field(default_factory=list)
    hidden: list[bool] = field(default_factory=list)  # outcome unknown (censored)
    signals: dict[str, list[float]] = field(default_factory=dict)


class Session:
    """Learn and anticipate on a live stream, one call per camera frame.

    Parameters
    ----------
    rate_hz : float
        Camera (and control) rate.
    width, height : int
        Image size in pixels.
    horizon : int
        T, frames ahead to forecast (delay + 1; ``flowahead align`` estimates the delay).
    grid : Grid or (rows, cols)
        Flow grid (default 4 rows x 5 columns).
    camera : Intrinsics, optional
        The camera (default: principal point at the image centre).
    anticipators : iterable of str
        Names for :func:`~flowahead.anticipation.anticipator.make_anticipator`.
    main : str
        The anticipator whose alarm counts, or "auto" (highest PR-AUC before the first
        :meth:`censor`).
    flow_method : str
        Flow estimator (dis, farneback, phase).
    action_encoding : {"onehot", "command"}
        How the command enters the forecaster: the five discrete actions or (v, w).
    use_velocity : bool
        Whether the measured velocity enters the forecaster (False for a robot without
        odometry: a tick with unknown velocity is otherwise never learnt).
    forecaster : StreamForecaster, optional
        A forecaster to use instead of a new FlowForecaster (e.g. one loaded from a file).
    max_false_alarms_per_min : float
        Budget of the online threshold choice.
    min_bumps : int
        Bumps needed before thresholds are learnt.
    prior_time_to_contact_s : float or None
        Until then, the ``ttc`` anticipator's threshold is its signal at this time to
        contact (:meth:`~flowahead.anticipation.ttc.TimeToContactAnticipator.signal_at`
        of its inverse, under the calibration learnt so far) and, with ``main="auto"``,
        it is the main anticipator. None: no alarm before thresholds are learnt.
    rethreshold_s : float
        Seconds between threshold (and main) updates.
    threshold_window_s : float or None
        Thresholds and the main anticipator are chosen on this many last seconds (None:
        the whole history). The signals' calibration changes while they learn, and early
        uncalibrated signals would otherwise keep a threshold too high to ever alarm in
        time (measured on tuning world 3: looming's threshold 0.998 on the whole first
        2 minutes, 0.60 on their last 40 s, which warned every bump there a second ahead).
        A window with fewer than ``min_bumps`` bumps keeps the thresholds as they are.
    log : RerunLog, optional
        Where every tick is logged (:class:`flowahead.live.viz.RerunLog`).

    Examples
    --------
    >>> session = Session(rate_hz=15.0, width=64, height=48, horizon=3)
    >>> rng = np.random.default_rng(0)
    >>> frame = (rng.random((48, 64, 3)) * 255).astype(np.uint8)
    >>> tick = session.step(frame, (0.3, 0.0), (0.3, 0.0), False)
    >>> tick.forecast.mean.shape, sorted(tick.danger), tick.alarm
    ((4, 5, 2), ['credit', 'looming', 'td', 'ttc'], False)
    """

    def __init__(
        self,
        *,
        rate_hz: float,
        width: int,
        height: int,
        horizon: int = 7,
        grid: Grid | tuple[int, int] = DEFAULT_GRID,
        camera: Intrinsics | None = None,
        anticipators: Iterable[str] = ANTICIPATOR_NAMES,
        main: str = "auto",
        flow_method: str = "dis",
        action_encoding: str = "onehot",
        use_velocity: bool = True,
        forecaster: StreamForecaster | None = None,
        max_false_alarms_per_min: float = 1.0,
        min_bumps: int = 2,
        prior_time_to_contact_s: float | None = PRIOR_TIME_TO_CONTACT_S,
        rethreshold_s: float = 20.0,
        threshold_window_s: float | None = 90.0,
        log: RerunLog | None = None,
    ) -> None:
        self.spec = StreamSpec.of(rate_hz, grid, width, height, camera)
        names = tuple(anticipators)
        if not names:
            raise InvalidParameterError("a session needs at least one anticipator")
        if main != "auto" and main not in names:
            raise InvalidParameterError(
                f"main anticipator {main!r} is not among {', '.join(names)} (or use 'auto')"
            )
        if action_encoding not in ("onehot", "command"):
            raise InvalidParameterError(
                f"action_encoding must be 'onehot' or 'command', got {action_encoding!r}"
            )
        if not max_false_alarms_per_min > 0 or min_bumps < 1 or not rethreshold_s > 0:
            raise InvalidParameterError(
                "max_false_alarms_per_min and rethreshold_s must be positive, min_bumps >= 1"
            )
        if prior_time_to_contact_s is not None and not (
            math.isfinite(prior_time_to_contact_s) and prior_time_to_contact_s > 0
        ):
            raise InvalidParameterError(
                f"prior_time_to_contact_s must be positive or None, got {prior_time_to_contact_s}"
            )
        self.forecaster = forecaster or FlowForecaster(
            horizon,
            grid=self.spec.grid,
            action_encoding=action_encoding,
            use_velocity=use_velocity,
        )
        if tuple(self.forecaster.spec.grid) != tuple(self.spec.grid):
            raise DataError(
                f"forecaster grid {tuple(self.forecaster.spec.grid)} differs from the "
                f"session's {tuple(self.spec.grid)}"
            )
        self.anticipators = {name: make_anticipator(name, self.spec) for name in names}
        self.flow_method = flow_method
        self._extractor: Any = None
        self.auto_main = main == "auto"
        # Before thresholds are learnt, ttc (where it runs) alarms at this expansion rate.
        self._prior_rate = (
            None
            if prior_time_to_contact_s is None or "ttc" not in names
            else 1.0 / float(prior_time_to_contact_s)
        )
        has_prior = self._prior_rate is not None
        self.main = main if not self.auto_main else ("ttc" if has_prior else names[0])
        self.thresholds = {name: math.inf for name in names}
        self.thresholds_learnt = False  # whether thresholds have been chosen from bumps yet
        self.max_false_alarms_per_min = float(max_false_alarms_per_min)
        self.min_bumps = int(min_bumps)
        self.rethreshold_frames = max(1, int(round(rethreshold_s * rate_hz)))
        if threshold_window_s is not None and not threshold_window_s > 0:
            raise InvalidParameterError(
                f"threshold_window_s must be positive or None, got {threshold_window_s}"
            )
        self.window_frames = (
            None if threshold_window_s is None else max(1, int(round(threshold_window_s * rate_hz)))
        )
        self.log = log
        self._history = _History(signals={name: [] for name in names})
        self.frame = 0
        self.last: Tick | None = None
        self._hide_until = -1  # frames before this one are censored
        self._first_hidden: int | None = None  # the first censored tick (main choice ends)

    @property
    def rate_hz(self) -> float:
        """The stream's rate."""
        return self.spec.rate_hz

    # ------------------------------------------------------------------ the tick
    def step(
        self,
        image: np.ndarray,
        command: Any,
        velocity: Any,
        bump: bool,
        *,
        time: float | None = None,
    ) -> Tick:
        """One camera frame: flow, learn, forecast T ahead, danger signals.

        Parameters
        ----------
        image : (H, W, 3) uint8 or (H, W)
            The camera frame.
        command : (v, w)
            The command sent at this frame (m/s, rad/s); it is matched to one of the five
            discrete actions where it is one (``io.actions.action_from_command``).
        velocity : (v, w)
            Measured velocity (NaN where the robot has no odometry).
        bump : bool
            Whether a bumper is pressed.
        time : float, optional
            The frame's time in seconds (default frame / rate).
        """
        if self._extractor is None:
            from flowahead.vision import GridFlowExtractor

            self._extractor = GridFlowExtractor(self.flow_method, self.spec.grid)
        image = np.asarray(image)
        if image.shape[:2] != (self.spec.height, self.spec.width):
            raise DataError(
                f"image is {image.shape[1]}x{image.shape[0]}, the session expects "
                f"{self.spec.width}x{self.spec.height}"
            )
        flow, _ = self._extractor.step(image)
        return self.step_flow(flow, command, velocity, bump, time=time, image=image)

    def step_flow(
        self,
        flow: np.ndarray,
        command: Any,
        velocity: Any,
        bump: bool,
        *,
        time: float | None = None,
        image: np.ndarray | None = None,
        action: int | None = None,
    ) -> Tick:
        """:meth:`step` for a tick whose grid flow is already known (a recorded stream).

        ``action`` gives the discrete action index where the caller knows it (a
        Recording's ``action``); by default it is matched from ``command``.
        """
        flow = np.asarray(flow, dtype=np.float64)
        if flow.shape != (*self.spec.grid, 2):
            raise DataError(f"flow must be {(*self.spec.grid, 2)}, got {flow.shape}")
        command = np.asarray(command, dtype=np.float64).reshape(2)
        velocity = np.asarray(velocity, dtype=np.float64).reshape(2)
        if action is None:
            action = action_from_command(float(command[0]), float(command[1]))
        bump = bool(bump)
        forecast = self.forecaster.step(flow, int(action), velocity, command)
        if self._prior_rate is not None and not self.thresholds_learnt:
            # in the calibration this tick's signal uses
            self.thresholds["ttc"] = self.anticipators["ttc"].signal_at(self._prior_rate)
        danger = {
            name: float(a.update(flow, int(action), velocity, bump, forecast))
            for name, a in self.anticipators.items()
        }
        self._remember(danger, bump)
        tick = Tick(
            frame=self.frame,
            time=self.frame / self.rate_hz if time is None else float(time),
            flow=flow,
            forecast=forecast,
            danger=danger,
            thresholds=dict(self.thresholds),
            main=self.main,
            n_components=int(self.forecaster.n_components),
        )
        self.frame += 1
        self.last = tick
        if self.log is not None:
            self.log.tick(tick, image=image, bump=bump)
        return tick

    # ------------------------------------------------------------------ interventions
    def censor(self) -> None:
        """An intervention hides the outcome of the recent ticks (a guarded stop).

        The anticipators forget the ticks they had not labelled yet
        (:meth:`~flowahead.anticipation.anticipator.Anticipator.censor`) and the last and
        next :data:`CENSOR_S` seconds are left out of the threshold choice.
        """
        for a in self.anticipators.values():
            a.censor()
        n = int(round(CENSOR_S * self.rate_hz))
        hidden = self._history.hidden
        start = max(0, len(hidden) - n)
        hidden[start:] = [True] * (len(hidden) - start)
        if self._first_hidden is None:
            self._first_hidden = start
        self._hide_until = self.frame + n

    def pause(self) -> None:
        """A gap in the stream (the robot was carried, the program paused): nothing learnt
        spans it."""
        self.forecaster.break_stream()
        for a in self.anticipators.values():
            a.reset()
        if self._extractor is not None:
            self._extractor.reset()

    # ------------------------------------------------------------------ online choices
    def _remember(self, danger: dict[str, float], bump: bool) -> None:
        h = self._history
        h.bump.append(bump)
        h.hidden.append(self.frame < self._hide_until)
        for name, value in danger.items():
            h.signals[name].append(value)
        if (self.frame + 1) % self.rethreshold_frames == 0:
            self.rethreshold()

    def rethreshold(self) -> None:
        """Choose every threshold again on the recent ticks, and the main anticipator on
        all of them.

        Censored ticks (after a guarded stop) are left out. They are the ticks where the
        signal was high, so what remains under-counts false alarms: where they are more
        than half of the window, the thresholds stay as they are (otherwise each stop
        would lower them and bring more stops). The main anticipator is chosen by PR-AUC
        over every tick before the first intervention (a window's few bumps make its
        PR-AUC noisy), and stays as it is once none is left to choose on: the
        anticipator the guard acts on cannot be compared with the others after that,
        because its alarms remove the bumps that would have proved it right and leave
        those it missed (measured on the demo's world 0, 3 guarded minutes: re-chosen
        over the uncensored ticks, the main moved from ttc to credit, with 34 stops of
        which 28 false; kept, ttc made 22 stops, 10 false).
        """
        h = self._history
        start = 0 if self.window_frames is None else max(0, len(h.bump) - self.window_frames)
        bump = np.asarray(h.bump[start:], dtype=bool)
        hidden = np.asarray(h.hidden[start:], dtype=bool)
        if bump_onsets(bump, self.rate_hz, 1.0).size < self.min_bumps:
            return
        if hidden.mean() > MAX_HIDDEN_SHARE:
            return
        chosen = False
        for name, values in h.signals.items():
            s = np.asarray(values[start:], dtype=np.float64)
            s[hidden] = np.nan
            if not rose_outside_contact(s, bump, self.rate_hz):
                continue  # nothing yet to scale a threshold by: it keeps its own
            self.thresholds[name] = choose_threshold(
                s, bump, self.rate_hz, self.max_false_alarms_per_min
            )
            chosen = True
        self.thresholds_learnt = self.thresholds_learnt or chosen
        if self.auto_main:
            end = len(h.bump) if self._first_hidden is None else self._first_hidden
            before = np.asarray(h.bump[:end], dtype=bool)
            if bump_onsets(before, self.rate_hz, 1.0).size < self.min_bumps:
                return
            aucs = {
                name: pr_auc(np.asarray(values[:end], dtype=np.float64), before, self.rate_hz)
                for name, values in h.signals.items()
            }
            self.main = best_by_pr_auc(aucs) or self.main


def timed_frames(rate_hz: float, realtime: bool) -> Iterable[int]:
    """Frame indices 0, 1, ...; with ``realtime`` each is yielded no sooner than its time
    (frame / rate after the first), so a loop runs at camera rate."""
    start = _time.perf_counter()
    n = 0
    while True:
        if realtime:
            wait = start + n / rate_hz - _time.perf_counter()
            if wait > 0:
                _time.sleep(wait)
        yield n
        n += 1
