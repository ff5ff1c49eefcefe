"""A joystick-like operator: seeded, human-like hold times, mostly forward, and careless
now and then, so that the robot bumps into things about one to four times a minute.

The operator watches the robot (it is given obstacle distances along a fan of bearings,
as a person sees the room), holds each action for a log-normally distributed time, turns
towards open space and keeps a safety margin while exploring. Now and then it picks an
obstacle well ahead and drives straight at it until the bump, so that every intended bump
follows a deliberate forward approach. After a bump it stops, backs off only as far as
the space behind allows and turns away, never turning in place while a chassis corner
would touch. A watchdog ends any stretch in which the robot is commanded to move but does
not.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flowahead.io.actions import ACTION_NAMES
from flowahead.sim.robot import CHASSIS_HALF, FRONT_BUMPER_X, REAR_BUMPER_X

STOP, FORWARD, BACKWARD, LEFT, RIGHT = (
    ACTION_NAMES.index(n) for n in ("stop", "forward", "backward", "left", "right")
)
# Bearings (radians, robot frame, left positive) at which the operator judges free space.
# Dense ahead (no obstacle in the swept lane slips between rays) and around the rear
# corners, which sweep furthest when turning in place.
BEARINGS = np.deg2rad(
    [0, 6, -6, 12, -12, 18, -18, 25, -25, 32, -32, 40, -40, 60, -60, 90, -90]
    + [120, -120, 140, -140, 160, -160, 180]
)
HALF_WIDTH = CHASSIS_HALF[1] + 0.08
# Radius swept by the chassis corners when turning in place (the rear corners reach furthest).
TURN_RADIUS = float(np.hypot(max(FRONT_BUMPER_X, -REAR_BUMPER_X), CHASSIS_HALF[1]))


def free_distance(ranges: np.ndarray, bearings: np.ndarray, *, backwards: bool = False) -> float:
    """Free distance ahead (or behind) in the robot's swept corridor, beyond its bumper.

    ``ranges`` are obstacle distances from the axle midpoint along ``bearings`` (radians,
    robot frame), e.g. ``RobotEnv.ranges(BEARINGS)``; inf where nothing is in the lane.

    >>> ranges = np.full(len(BEARINGS), np.inf)
    >>> ranges[0] = 2.0  # a wall 2 m straight ahead of the axle
    >>> round(free_distance(ranges, BEARINGS), 3) == round(2.0 - FRONT_BUMPER_X, 3)
    True
    """
    ranges = np.asarray(ranges, dtype=float)
    along = ranges * np.cos(bearings)
    across = np.abs(ranges * np.sin(bearings))
    in_lane = across < HALF_WIDTH
    if backwards:
        sel = in_lane & (along < 0)
        return float((-along[sel]).min() + REAR_BUMPER_X) if sel.any() else np.inf
    sel = in_lane & (along > 0)
    return float(along[sel].min() - FRONT_BUMPER_X) if sel.any() else np.inf


@dataclass
class DriverSettings:
    """Operator habits (times in seconds, distances in metres beyond the bumper).

    Attributes
    ----------
    cruise_median, turn_median, pause_median, reverse_median : float
        Median hold times of forward, turning, stopping and reversing.
    hold_spread : float
        Log-normal sigma of every hold time.
    careless : float
        Probability, just after a bump, that a forward drive towards an obstacle at
        ``ram_min`` to ``ram_max`` ahead is a deliberate drive into it.
    careless_growth_s : float
        That probability grows by one per this many seconds without a bump, so that
        sparse rooms still see a bump every minute or so.
    ram_min, ram_max : float
        Range of clearances ahead from which a drive into an obstacle starts (far enough
        for over a second of straight forward driving before the contact).
    avoid_distance : float
        Clearance ahead at which the operator, when not driving into it, turns away.
    rear_margin : float
        Clearance behind at which reversing stops (plus the distance covered during
        the reaction time).
    turn_margin : float
        Clearance beyond the chassis corners' swept circle needed to turn in place.
    stuck_after : float
        Seconds of commanded but absent motion after which the operator backs off.
    """

    cruise_median: float = 2.8
    turn_median: float = 1.1
    pause_median: float = 0.6
    reverse_median: float = 0.9
    hold_spread: float = 0.45
    careless: float = 0.15
    careless_growth_s: float = 50.0
    ram_min: float = 0.8
    ram_max: float = 3.0
    avoid_distance: float = 0.5
    rear_margin: float = 0.25
    turn_margin: float = 0.03
    stuck_after: float = 2.5


@dataclass
class JoystickDriver:
    """Chooses one of the five discrete actions per frame.

    Parameters
    ----------
    seed : int
        Seed of the operator's choices.
    rate_hz : float
        Frame rate (hold times are counted in frames).
    settings : DriverSettings
        Habits.

    Examples
    --------
    In a simulation the inputs come from :class:`~flowahead.sim.RobotEnv`:
    ``driver.act(bump=obs["bump"], velocity=obs["velocity"], ranges=env.ranges(driver.bearings))``.
    Here the robot stands in open space, 5 m from everything:

    >>> driver = JoystickDriver(seed=1, rate_hz=15.0)
    >>> still, open_space = np.zeros(2), np.full(len(driver.bearings), 5.0)
    >>> actions = [driver.act(bump=False, velocity=still, ranges=open_space) for _ in range(8)]
    >>> [ACTION_NAMES[a] for a in actions[5:]]
    ['stop', 'forward', 'forward']
    >>> driver.reset()  # the same seed replays the same choices
    >>> actions == [driver.act(bump=False, velocity=still, ranges=open_space) for _ in range(8)]
    True
    """

    seed: int
    rate_hz: float
    settings: DriverSettings = field(default_factory=DriverSettings)
    bearings: np.ndarray = field(default_factory=lambda: BEARINGS.copy())

    def __post_init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        """Forget everything; the same seed replays the same choices for the same inputs."""
        self._rng = np.random.default_rng([int(self.seed), 0xD21])
        self._plan: list[tuple[int, int]] = []  # queued (action, frames), e.g. a recovery
        self._action = STOP
        self._left = int(self.rate_hz * 0.5)
        self._ramming = False  # driving into the obstacle ahead on purpose
        self._refused = 0  # turns refused in a row because a corner would touch
        self._still = 0  # frames commanded to move without moving
        self._bumped_for = 0
        self._since_bump = 0  # frames since the last bump

    # ------------------------------------------------------------------ helpers
    def _frames(self, median: float) -> int:
        t = median * np.exp(self.settings.hold_spread * self._rng.normal())
        return max(2, int(round(t * self.rate_hz)))

    def _clear(self, ranges: np.ndarray, backwards: bool = False) -> float:
        return free_distance(ranges, self.bearings, backwards=backwards)

    def _rear_ok(self, ranges: np.ndarray, speed: float) -> bool:
        """Whether there is room to (keep) reversing at ``speed`` m/s."""
        margin = self.settings.rear_margin + 0.5 * abs(speed)  # reaction time and delay
        return self._clear(ranges, backwards=True) > margin

    def _turn_ok(self, ranges: np.ndarray) -> bool:
        """Whether the chassis corners stay clear of everything when turning in place."""
        return float(ranges.min()) > TURN_RADIUS + self.settings.turn_margin

    def _turn(self, ranges: np.ndarray, frames: int) -> None:
        """Turn towards open space, first backing (or pulling) off when a corner would touch."""
        side = self._open_side(ranges)
        if self._turn_ok(ranges) or self._refused >= 2:
            # After two nudges that did not make room, the operator turns slowly anyway.
            self._refused = 0
            self._set(side, frames)
            return
        self._refused += 1
        if self._rear_ok(ranges, 0.3):
            self._plan.insert(0, (side, frames))
            self._set(BACKWARD, self._frames(0.6))
        elif self._clear(ranges) > self.settings.avoid_distance:
            self._plan.insert(0, (side, frames))
            self._set(FORWARD, self._frames(0.6))
        else:  # boxed in: a careful slow turn is all that is left
            self._refused = 0
            self._set(side, frames)

    def _open_side(self, ranges: np.ndarray) -> int:
        """LEFT or RIGHT, drawn towards the side with more free space."""
        side = np.sign(self.bearings)
        front = np.abs(self.bearings) <= np.pi / 2 + 1e-9
        space = np.minimum(ranges, 6.0) ** 2
        left = space[(side > 0) & front].sum() + 1e-3
        right = space[(side < 0) & front].sum() + 1e-3
        return LEFT if self._rng.random() < left / (left + right) else RIGHT

    def _set(self, action: int, frames: int) -> None:
        self._action, self._left = action, frames
        if action != FORWARD:
            self._ramming = False

    def _start(self, action: int, frames: int, ranges: np.ndarray) -> None:
        """Begin a queued or chosen action, checking first that there is room for it."""
        if action in (LEFT, RIGHT):
            self._turn(ranges, frames)
        elif action == BACKWARD and not self._rear_ok(ranges, 0.0):
            self._set(STOP, self._frames(self.settings.pause_median))
        else:
            self._set(action, frames)

    def _forward(self, ranges: np.ndarray) -> None:
        """Drive forward; now and then straight at an obstacle ahead, on purpose."""
        s = self.settings
        self._set(FORWARD, self._frames(s.cruise_median))
        ahead = self._clear(ranges)
        if s.ram_min <= ahead <= s.ram_max:
            wander = self._since_bump / (s.careless_growth_s * self.rate_hz)
            if self._rng.random() < s.careless + wander:
                self._ramming = True  # hold forward until the bump (or well past it)
                self._left = int(self.rate_hz * (ahead / 0.3 + 3.0))

    def _recover(self, ranges: np.ndarray, *, from_rear: bool = False) -> None:
        """Stop, back off (or pull forward after a rear bump), then turn away."""
        self._plan = [
            (FORWARD if from_rear else BACKWARD, self._frames(1.1)),
            (self._open_side(ranges), self._frames(1.6)),
        ]
        self._set(STOP, self._frames(self.settings.pause_median + 0.2))

    def _next_spontaneous(self, ranges: np.ndarray) -> None:
        s = self.settings
        r = self._rng.random()
        if self._action == FORWARD:
            if r < 0.62:
                self._turn(ranges, self._frames(s.turn_median))
            elif r < 0.82:
                self._set(STOP, self._frames(s.pause_median))
            elif r < 0.9 and self._clear(ranges, backwards=True) > 0.8:
                self._set(BACKWARD, self._frames(s.reverse_median))
            else:
                self._forward(ranges)
        elif self._clear(ranges) > s.avoid_distance + 0.3:
            self._forward(ranges)
        else:
            self._turn(ranges, self._frames(s.turn_median))

    # ------------------------------------------------------------------ the operator
    def act(self, *, bump: bool, velocity: np.ndarray, ranges: np.ndarray) -> int:
        """The action for this frame.

        Parameters
        ----------
        bump : bool
            Bumper state at this frame.
        velocity : array (2,)
            Encoder (v, w) at this frame.
        ranges : array
            Obstacle distance along each of :attr:`bearings` from the axle midpoint.

        Returns
        -------
        int
            Index into ``ACTION_NAMES``.
        """
        ranges = np.asarray(ranges, dtype=float)
        s = self.settings
        moving = abs(float(velocity[0])) > 0.04 or abs(float(velocity[1])) > 0.12
        self._still = 0 if (moving or self._action == STOP) else self._still + 1
        self._bumped_for = self._bumped_for + 1 if bump else 0
        self._since_bump = 0 if bump else self._since_bump + 1
        if bump and self._bumped_for == 1 and self._action != STOP:
            self._recover(ranges, from_rear=self._action == BACKWARD)
        elif self._still > s.stuck_after * self.rate_hz:
            self._still = 0
            self._recover(
                ranges,
                from_rear=self._action == BACKWARD
                or self._clear(ranges) > self._clear(ranges, backwards=True),
            )
        elif self._action == FORWARD and not self._ramming:
            if self._clear(ranges) < s.avoid_distance:
                self._plan.clear()
                self._turn(ranges, self._frames(s.turn_median + 0.4))
        elif self._action == BACKWARD and not self._rear_ok(ranges, float(velocity[0])):
            self._set(STOP, self._frames(s.pause_median))
        self._left -= 1
        if self._left <= 0:
            if self._plan:
                self._start(*self._plan.pop(0), ranges)
            else:
                self._next_spontaneous(ranges)
        return self._action
