"""Settings of a simulated run."""

from __future__ import annotations

import math
from dataclasses import dataclass

from flowahead.errors import InvalidParameterError


@dataclass(frozen=True)
class SimConfig:
    """Everything that determines a simulated run, given the driver's seed.

    Attributes
    ----------
    world_seed : int
        Seed of the room (layout, textures, lights).
    rate_hz : float
        Camera frame rate and control rate.
    width, height : int
        Camera image size in pixels.
    actuation_delay_s : float
        Transport delay between a command and the start of the motion it causes.
    moving_obstacles : bool
        Add a person-sized box walking back and forth across the room.
    driver_seed : int or None
        Seed of the joystick driver; None derives it from ``world_seed``.
    render : bool
        Render RGB and depth each frame (off for fast kinematics-only runs).
    continuous_actions : bool
        Advertise a Box (v, w) action space instead of Discrete(5) (both are accepted).
    response_time_s : float
        Time constant of the first-order velocity response.
    max_linear_accel, max_angular_accel : float
        Acceleration limits (m/s^2, rad/s^2).
    encoder_noise : float
        Per-wheel encoder noise as a fraction of wheel speed.
    fovy_deg, camera_height, camera_pitch_deg : float
        Camera vertical field of view, height above the floor and downward tilt.
    shadows : bool
        Render shadows (slower; off by default).
    walker_speed : float
        Walking speed of the moving obstacle in m/s.
    physics_dt_max : float
        Largest physics step; the step is chosen so a frame is a whole number of steps.
    """

    world_seed: int = 0
    rate_hz: float = 15.0
    width: int = 320
    height: int = 240
    actuation_delay_s: float = 0.4
    moving_obstacles: bool = False
    driver_seed: int | None = None
    render: bool = True
    continuous_actions: bool = False
    response_time_s: float = 0.1
    max_linear_accel: float = 2.5
    max_angular_accel: float = 6.0
    encoder_noise: float = 0.02
    fovy_deg: float = 43.0
    camera_height: float = 1.05
    camera_pitch_deg: float = 24.0
    shadows: bool = False
    walker_speed: float = 0.5
    physics_dt_max: float = 0.005

    def __post_init__(self) -> None:
        if int(self.world_seed) != self.world_seed or self.world_seed < 0:
            raise InvalidParameterError(
                f"world_seed must be a non-negative integer, got {self.world_seed}"
            )
        if self.driver_seed is not None and (
            int(self.driver_seed) != self.driver_seed or self.driver_seed < 0
        ):
            raise InvalidParameterError(
                f"driver_seed must be a non-negative integer, got {self.driver_seed}"
            )
        if not (math.isfinite(self.rate_hz) and 1.0 <= self.rate_hz <= 120.0):
            raise InvalidParameterError(f"rate_hz must be between 1 and 120, got {self.rate_hz}")
        if not (16 <= int(self.width) <= 4096 and 16 <= int(self.height) <= 4096):
            raise InvalidParameterError(
                f"image size must be 16..4096 pixels, got {self.width}x{self.height}"
            )
        if not (math.isfinite(self.actuation_delay_s) and 0.0 <= self.actuation_delay_s <= 10.0):
            raise InvalidParameterError(
                f"actuation_delay_s must be between 0 and 10 seconds, got {self.actuation_delay_s}"
            )
        if not 1.0 <= self.fovy_deg <= 170.0:
            raise InvalidParameterError(f"fovy_deg must be between 1 and 170, got {self.fovy_deg}")

    @property
    def substeps(self) -> int:
        """Physics steps per frame."""
        return max(1, math.ceil(1.0 / (self.rate_hz * self.physics_dt_max) - 1e-9))

    @property
    def physics_dt(self) -> float:
        """Physics time step: exactly 1 / (rate_hz * substeps)."""
        return 1.0 / (self.rate_hz * self.substeps)

    @property
    def resolved_driver_seed(self) -> int:
        """The driver's seed (derived from the world seed when not given)."""
        return int(self.driver_seed) if self.driver_seed is not None else self.world_seed + 1000
