"""Between command and motion: transport delay, first-order response, acceleration limits;
and the wheel encoders that measure the result.

The delay and lag are what make the effect of an action reach the camera some frames later,
as on the real robot, so the learner has a true horizon to discover.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from flowahead.errors import InvalidParameterError
from flowahead.sim.robot import AXLE_TRACK, WHEEL_RADIUS


@dataclass
class ActuationModel:
    """Commanded (v, w) to the reference velocity the base servos follow.

    A command given at time t takes effect at t + ``delay_s`` (transport delay); the
    reference then follows it with a first-order lag of time constant ``tau_s`` whose rate
    of change is capped at ``max_linear_accel`` / ``max_angular_accel``.

    Parameters
    ----------
    delay_s : float
        Transport delay in seconds (>= 0).
    tau_s : float
        First-order time constant in seconds.
    max_linear_accel : float
        Acceleration limit in m/s^2.
    max_angular_accel : float
        Angular acceleration limit in rad/s^2.
    """

    delay_s: float = 0.4
    tau_s: float = 0.1
    max_linear_accel: float = 2.5
    max_angular_accel: float = 6.0
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(2))
    _pending: deque = field(default_factory=deque, repr=False)
    _target: np.ndarray = field(default_factory=lambda: np.zeros(2), repr=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.delay_s) and self.delay_s >= 0.0):
            raise InvalidParameterError(
                f"actuation delay must be a non-negative number of seconds, got {self.delay_s}"
            )
        if not self.tau_s > 0.0:
            raise InvalidParameterError(
                f"actuation time constant must be positive, got {self.tau_s}"
            )

    def reset(self) -> None:
        """Stand still with nothing in the pipeline."""
        self.velocity = np.zeros(2)
        self._target = np.zeros(2)
        self._pending.clear()

    def command(self, time: float, v: float, w: float) -> None:
        """Issue (v, w) at ``time``; it takes effect ``delay_s`` later."""
        self._pending.append((time + self.delay_s, np.array([v, w], dtype=float)))

    def advance(self, time: float, dt: float) -> np.ndarray:
        """Move the reference from ``time`` to ``time + dt``; return the new (v, w)."""
        # Half a step of tolerance so that a delay that is a multiple of dt lands on time.
        while self._pending and self._pending[0][0] <= time + 0.5 * dt:
            self._target = self._pending.popleft()[1]
        alpha = 1.0 - math.exp(-dt / self.tau_s)
        change = alpha * (self._target - self.velocity)
        limit = dt * np.array([self.max_linear_accel, self.max_angular_accel])
        self.velocity = self.velocity + np.clip(change, -limit, limit)
        return self.velocity


@dataclass
class WheelEncoders:
    """Wheel-encoder odometry: true (v, w) through per-wheel noise and tick quantisation.

    Each wheel's speed gets Gaussian noise of ``relative_noise`` times its magnitude plus
    ``absolute_noise`` (m/s), then is quantised to the encoder resolution over one frame,
    and (v, w) are formed from the two wheels, as a robot's odometry does.

    Parameters
    ----------
    rate_hz : float
        Frame rate (sets the tick quantum of a speed measured over one frame).
    relative_noise : float
        Per-wheel noise as a fraction of wheel speed (slip, uneven floor).
    absolute_noise : float
        Per-wheel noise floor in m/s.
    ticks_per_rev : int
        Encoder ticks per wheel revolution after the gearbox (a Pioneer 3 has ~19 000).
    """

    rate_hz: float
    relative_noise: float = 0.02
    absolute_noise: float = 0.003
    ticks_per_rev: int = 20000

    def measure(self, true_vw: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Noisy (v, w) as float32 from the true (v, w)."""
        v, w = float(true_vw[0]), float(true_vw[1])
        wheels = np.array([v - w * AXLE_TRACK / 2, v + w * AXLE_TRACK / 2])
        noisy = wheels + rng.normal(0.0, 1.0, 2) * (
            self.relative_noise * np.abs(wheels) + self.absolute_noise
        )
        quantum = 2 * np.pi * WHEEL_RADIUS / self.ticks_per_rev * self.rate_hz
        noisy = np.round(noisy / quantum) * quantum
        left, right = noisy
        return np.array([(left + right) / 2, (right - left) / AXLE_TRACK], dtype=np.float32)
