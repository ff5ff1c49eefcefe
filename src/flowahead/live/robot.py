"""The simulated robot with the learner in the loop: ``flowahead live``.

Each camera frame of the MuJoCo robot (``sim.drive``: RobotEnv and the joystick driver)
goes through a :class:`~flowahead.live.Session` (flow, forecast, danger); with the guard the
driver's forward command is replaced by stop and a turn whenever the last tick alarmed
(:class:`~flowahead.live.Guard`). Everything is learnt online from the run's first frame.

The summary counts, from the simulator's truth:

* ``bumps``: bump events (presses at least 1 s apart, ``sim.events.bump_events``);
* ``distance_m``: path length of the axle midpoint;
* ``false_stops``: guarded stops with more than :data:`FALSE_STOP_M` of free corridor ahead
  (at the forward speed the robot was over 3 s from any contact, the look-ahead within which
  an alarm counts as true in ``collision_metrics``).
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flowahead.errors import InvalidParameterError
from flowahead.evaluation.collision_metrics import DEFAULT_MAX_LEAD_S
from flowahead.files import write_json
from flowahead.io.actions import ACTION_COMMANDS, LINEAR_SPEED, action_from_command
from flowahead.live.guard import Guard
from flowahead.live.session import PRIOR_TIME_TO_CONTACT_S, Session, timed_frames
from flowahead.progress import make_progress

FALSE_STOP_M = LINEAR_SPEED * DEFAULT_MAX_LEAD_S  # 0.9 m
#: Default alarm budget of a live run (false alarms per minute).
FALSE_ALARMS_PER_MIN = 2.0


@dataclass(frozen=True)
class LiveSettings:
    """One live run.

    Attributes
    ----------
    world_seed : int
        The simulated room (the driver's seed follows from it, as in ``simulate``).
    minutes : float
        Simulated minutes.
    guard : bool
        Let the main danger signal stop the robot.
    realtime : bool
        Pace the loop at camera rate (else as fast as it computes).
    horizon : int
        Forecast horizon T in frames (0.4 s actuation delay at 15 Hz: delay 6, T = 7).
    main : str
        Main anticipator or "auto".
    width, height : int
        Camera size.
    rate_hz : float
        Camera and control rate.
    actuation_delay_s : float
        The simulated robot's command-to-motion delay.
    driver_seed : int or None
        The joystick driver's seed (default: from the world seed).
    stop_s, back_s, turn_s : float
        The guard's stop, reverse and turn durations.
    false_alarms_per_min : float
        The session's alarm budget (``Session.max_false_alarms_per_min``): each
        anticipator's threshold is the lowest with at most this many false alarms per
        minute on the recent ticks. A guarded stop costs about 2.4 s, so the guard can
        afford more of them than a person reading alarms (checked on tuning worlds 5
        and 8).
    prior_time_to_contact_s : float or None
        Until thresholds are learnt, the ttc anticipator alarms at this time to contact
        (``Session.prior_time_to_contact_s``; None: no alarm before two bumps are seen).
    """

    world_seed: int = 0
    minutes: float = 3.0
    guard: bool = False
    realtime: bool = True
    horizon: int = 7
    main: str = "auto"
    width: int = 320
    height: int = 240
    rate_hz: float = 15.0
    actuation_delay_s: float = 0.4
    driver_seed: int | None = None
    stop_s: float = 0.6
    back_s: float = 0.6
    turn_s: float = 1.2
    false_alarms_per_min: float = FALSE_ALARMS_PER_MIN
    prior_time_to_contact_s: float | None = PRIOR_TIME_TO_CONTACT_S

    def __post_init__(self) -> None:
        if not (math.isfinite(self.minutes) and self.minutes > 0):
            raise InvalidParameterError(f"minutes must be positive, got {self.minutes}")
        if int(self.horizon) != self.horizon or self.horizon < 1:
            raise InvalidParameterError(
                f"horizon must be a positive number of frames, got {self.horizon}"
            )


@dataclass(frozen=True)
class LiveSummary:
    """What a live run measured (``--summary`` writes :meth:`to_dict` as JSON)."""

    world_seed: int
    minutes: float
    guard: bool
    bumps: int
    bumps_per_min: float
    distance_m: float
    false_stops: int
    false_stops_per_min: float
    stops: int
    main: str
    thresholds: dict[str, float | None]
    n_components: int
    frames: int
    ms_per_frame: float

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON values (inf thresholds become null)."""
        return asdict(self)

    def write(self, path: str | Path) -> Path:
        """Write the summary as JSON, atomically."""
        return write_json(Path(path), self.to_dict())


def run_live(
    settings: LiveSettings,
    *,
    log: Any = None,
    progress: bool = True,
) -> LiveSummary:
    """Drive the simulated robot with the learner (and the guard) in the loop.

    Parameters
    ----------
    settings : LiveSettings
    log : flowahead.live.viz.RerunLog, optional
        Stream (or save) every tick and the map to Rerun.
    progress : bool
        Show a progress bar.

    Examples
    --------
    >>> s = run_live(LiveSettings(minutes=0.05, width=64, height=48, realtime=False),
    ...              progress=False)
    >>> s.frames, s.guard, s.distance_m >= 0
    (45, False, True)
    """
    from flowahead.sim import JoystickDriver, RobotEnv, SimConfig
    from flowahead.sim.driver import BEARINGS, free_distance
    from flowahead.sim.events import bump_events
    from flowahead.sim.runner import drive, frames_of

    config = SimConfig(
        world_seed=settings.world_seed,
        rate_hz=settings.rate_hz,
        width=settings.width,
        height=settings.height,
        actuation_delay_s=settings.actuation_delay_s,
        driver_seed=settings.driver_seed,
    )
    env = RobotEnv(config)
    driver = JoystickDriver(config.resolved_driver_seed, config.rate_hz)
    session = Session(
        rate_hz=config.rate_hz,
        width=config.width,
        height=config.height,
        horizon=settings.horizon,
        camera=env.camera,
        main=settings.main,
        max_false_alarms_per_min=settings.false_alarms_per_min,
        prior_time_to_contact_s=settings.prior_time_to_contact_s,
        log=log,
    )
    guard = Guard(
        config.rate_hz, stop_s=settings.stop_s, back_s=settings.back_s, turn_s=settings.turn_s
    )
    n_frames = frames_of(settings.minutes, config.rate_hz)
    bumps = np.zeros(n_frames, dtype=bool)
    false_stops = 0
    distance = 0.0
    compute = 0.0
    start = env.reset(seed=config.world_seed)
    if log is not None:
        log.room(env.layout)
    pose = np.asarray(start[1]["robot_pose"], dtype=float)
    clock = iter(timed_frames(config.rate_hz, settings.realtime))

    def decide(n: int, obs: dict[str, Any], info: dict[str, Any], action: int) -> int:
        nonlocal false_stops, compute
        began = time.perf_counter()
        command = tuple(ACTION_COMMANDS[action])
        if settings.guard and session.last is not None:
            last = session.last
            command = guard.command(command, alarm=last.alarm, flow=last.flow)
            if guard.triggered:
                session.censor()
                clear = free_distance(env.ranges(BEARINGS), BEARINGS)
                false_stops += int(clear > FALSE_STOP_M)
                if log is not None:
                    log.at(session.frame, info["time"])
                    log.event("guard", f"stop at {info['time']:.1f} s (clear ahead {clear:.2f} m)")
            action = action_from_command(*command)
        if log is not None:
            log.pose(session.frame, info["time"], *info["robot_pose"][:2])
        session.step(obs["image"], command, obs["velocity"], obs["bump"], time=info["time"])
        compute += time.perf_counter() - began
        return action

    bar = make_progress() if progress else None
    try:
        with bar or contextlib.nullcontext():
            task = bar.add_task("live", total=n_frames) if bar is not None else None
            for n, obs, info, _ in drive(env, driver, n_frames, start=start, decide=decide):
                next(clock)
                bumps[n] = obs["bump"]
                xy = np.asarray(info["robot_pose"], dtype=float)
                distance += float(np.hypot(*(xy[:2] - pose[:2])))
                pose = xy
                if bar is not None:
                    bar.advance(task)
    finally:
        env.close()
    minutes = n_frames / config.rate_hz / 60.0
    n_bumps = int(bump_events(bumps, config.rate_hz).size)
    return LiveSummary(
        world_seed=settings.world_seed,
        minutes=minutes,
        guard=settings.guard,
        bumps=n_bumps,
        bumps_per_min=n_bumps / minutes,
        distance_m=distance,
        false_stops=false_stops,
        false_stops_per_min=false_stops / minutes,
        stops=guard.interventions,
        main=session.main,
        thresholds={k: (v if math.isfinite(v) else None) for k, v in session.thresholds.items()},
        n_components=int(session.forecaster.n_components),
        frames=n_frames,
        ms_per_frame=1000.0 * compute / n_frames,
    )
