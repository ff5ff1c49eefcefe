"""Drive the simulated robot with the joystick driver and write a Recording."""

from __future__ import annotations

import contextlib
import math
import signal
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

from flowahead.errors import DataError, InvalidParameterError
from flowahead.io.actions import ACTION_COMMANDS
from flowahead.io.recording import RecordingWriter
from flowahead.progress import make_progress
from flowahead.sim.config import SimConfig
from flowahead.sim.driver import JoystickDriver
from flowahead.sim.env import RobotEnv

FrameHook = Callable[[int, dict[str, Any], dict[str, Any]], Mapping[str, Any]]


def recording_attrs(env: RobotEnv) -> dict[str, Any]:
    """The Recording attributes of a simulated run (intrinsics and ground truth).

    Call after ``env.reset``: ``start_pose`` is the robot's pose at that moment.
    """
    cfg = env.config
    return {
        "rate_hz": float(cfg.rate_hz),
        "width": int(cfg.width),
        "height": int(cfg.height),
        **env.camera.as_attrs(),
        "world_seed": int(cfg.world_seed),
        "actuation_delay_s": float(cfg.actuation_delay_s),
        "driver_seed": int(cfg.resolved_driver_seed),
        "moving_obstacles": bool(cfg.moving_obstacles),
        "fovy_deg": float(cfg.fovy_deg),
        "start_pose": env.robot_pose(),
        "source": "flowahead.sim",
    }


class _StopRequests:
    """Record SIGINT / SIGTERM and let the frame loop raise at a safe point.

    Raising straight from a signal handler can land inside a garbage-collector callback,
    where Python prints and swallows the exception; checking a flag once per frame cannot
    be lost that way.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}

    def _handler(self, signum: int, frame: Any) -> None:  # noqa: ARG002
        self.signum = signum

    def check(self) -> None:
        """Raise KeyboardInterrupt if a stop was requested."""
        if self.signum is not None:
            raise KeyboardInterrupt(f"stopped by {signal.Signals(self.signum).name}")

    def __enter__(self) -> _StopRequests:
        try:
            for sig in self.SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handler)
        except ValueError:  # not the main thread: signals stay as they are
            pass
        return self

    def __exit__(self, *exc: Any) -> None:
        for sig, previous in self._previous.items():
            signal.signal(sig, previous)


def drive(
    env: RobotEnv,
    driver: JoystickDriver,
    n_frames: int,
    *,
    seed: int | None = None,
    start: tuple[dict[str, Any], dict[str, Any]] | None = None,
    decide: Callable[[int, dict[str, Any], dict[str, Any], int], int] | None = None,
) -> Iterator[tuple[int, dict[str, Any], dict[str, Any], int]]:
    """Yield (n, obs, info, action) for frames 0..n_frames-1; action is taken at frame n.

    The env is reset with ``seed`` unless ``start`` gives the (obs, info) of a fresh reset.
    ``decide(n, obs, info, driver_action)``, when given, returns the action actually taken
    (e.g. a guard that overrides the driver); the driver is not told.
    """
    obs, info = start if start is not None else env.reset(seed=seed)
    driver.reset()
    for n in range(n_frames):
        action = driver.act(
            bump=obs["bump"], velocity=obs["velocity"], ranges=env.ranges(driver.bearings)
        )
        if decide is not None:
            action = decide(n, obs, info, action)
        yield n, obs, info, action
        if n + 1 < n_frames:
            obs, _, _, _, info = env.step(action)


def simulate(
    config: SimConfig,
    minutes: float,
    out: str | Path,
    *,
    images: bool = True,
    depth: bool = True,
    camera_pose: bool = True,
    extra_streams: Iterable[str] = (),
    extra_attrs: Mapping[str, Any] | None = None,
    frame_hook: FrameHook | None = None,
    progress: bool = True,
) -> Path:
    """Run the joystick driver in the simulated room and write a Recording atomically.

    Frame n holds the observation at time n / rate_hz and the action chosen on seeing it
    (its command takes effect ``actuation_delay_s`` later).

    Parameters
    ----------
    config : SimConfig
        World, robot and camera settings.
    minutes : float
        Simulated duration.
    out : path-like
        Destination Recording (HDF5); it appears only when the run completes.
    images, depth, camera_pose : bool
        Which simulator streams to store.
    extra_streams : iterable of str
        Further streams (e.g. "flow", "flow_gt") whose per-frame values ``frame_hook``
        returns; flow streams need ``extra_attrs["grid"]``.
    extra_attrs : mapping, optional
        Merged into the Recording attributes (e.g. grid, flow_method).
    frame_hook : callable, optional
        ``frame_hook(n, obs, info) -> {name: value}`` for every name in ``extra_streams``.
        ``obs`` has image and depth whenever the hook is given.
    progress : bool
        Show a progress bar.

    Returns
    -------
    Path
        The written Recording.
    """
    if not (math.isfinite(minutes) and minutes > 0):
        raise InvalidParameterError(f"minutes must be a positive number, got {minutes}")
    extra_streams = tuple(extra_streams)
    if extra_streams and frame_hook is None:
        raise InvalidParameterError(f"extra_streams {list(extra_streams)} need a frame_hook")
    n_frames = frames_of(minutes, config.rate_hz)
    render = images or depth or frame_hook is not None
    if config.render != render:
        config = replace(config, render=render)
    env = RobotEnv(config)
    driver = JoystickDriver(config.resolved_driver_seed, config.rate_hz)
    streams = (
        tuple(
            name
            for name, keep in (("image", images), ("depth", depth), ("camera_pose", camera_pose))
            if keep
        )
        + extra_streams
    )
    start = env.reset(seed=config.world_seed)
    attrs = {**recording_attrs(env), **(extra_attrs or {})}
    try:
        bar = make_progress() if progress else None
        with (
            _StopRequests() as stop,
            RecordingWriter(out, attrs, streams=streams) as writer,
            bar or contextlib.nullcontext(),
        ):
            task = bar.add_task("simulating", total=n_frames) if bar is not None else None
            for n, obs, info, action in drive(env, driver, n_frames, start=start):
                frame = {
                    "time": n / config.rate_hz,
                    "action": action,
                    "command": ACTION_COMMANDS[action],
                    "velocity": obs["velocity"],
                    "bump": obs["bump"],
                    "image": obs.get("image") if images else None,
                    "depth": obs.get("depth") if depth else None,
                    "camera_pose": obs["camera_pose"] if camera_pose else None,
                }
                if frame_hook is not None:
                    extra = frame_hook(n, obs, info)
                    missing = [name for name in extra_streams if name not in extra]
                    if missing:
                        raise DataError(f"frame_hook returned no value for {missing} at frame {n}")
                    frame.update({name: extra[name] for name in extra_streams})
                writer.append(**frame)
                stop.check()
                if bar is not None:
                    bar.advance(task)
    finally:
        env.close()
    return Path(out)


def frames_of(minutes: float, rate_hz: float) -> int:
    """Number of frames in ``minutes`` at ``rate_hz``."""
    return max(2, int(round(minutes * 60.0 * rate_hz)))
