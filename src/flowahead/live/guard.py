"""The guard: when the main danger signal alarms, a forward command becomes stop, then a turn.

The guard sits between the robot's operator (a person, a planner, the simulated driver) and
its wheels. It reads the last tick of a :class:`~flowahead.live.Session` (computed with
the command actually sent, so the forecaster and the anticipators learn what the robot did)
and, when that tick's main signal reached its threshold while the operator asks to drive
forward, replaces the command by a stop for ``stop_s`` seconds, a reverse for ``back_s``
seconds along the path it has just driven forward (known free: a robot whose camera looks
ahead cannot see behind it, but it came from there; the room it makes keeps the chassis
corners off the obstacle while turning), and a turn in place for ``turn_s`` seconds towards
the side whose flow is smaller (nearer surfaces flow faster when the robot translates, so the
obstacle is on the side that flows more). The reverse is never longer than the forward
drive just before the alarm. The operator's command passes through unchanged otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flowahead.errors import InvalidParameterError
from flowahead.io.actions import ANGULAR_SPEED, LINEAR_SPEED


def away_side(flow: np.ndarray) -> int:
    """+1 (turn left) or -1 (turn right): away from the image half that flows more.

    >>> flow = np.zeros((4, 5, 2)); flow[:, :2, 0] = -3.0   # the left columns stream by
    >>> away_side(flow)
    -1
    """
    mag = np.linalg.norm(np.nan_to_num(np.asarray(flow, dtype=float)), axis=-1)
    cols = mag.shape[1]
    left, right = mag[:, : cols // 2].mean(), mag[:, cols - cols // 2 :].mean()
    return -1 if left > right else 1


@dataclass
class Guard:
    """Stop, back along the path just driven, then turn away, when the danger alarms while
    driving forward.

    Parameters
    ----------
    rate_hz : float
        Control rate (one :meth:`command` per frame).
    stop_s : float
        Seconds of stop after an alarm.
    back_s : float
        Seconds of reverse after the stop (at most the seconds driven forward just before).
    turn_s : float
        Seconds of turning in place after the stop.
    turn_rate : float
        rad/s of the turn (default the discrete actions' 0.6).

    Attributes
    ----------
    interventions : int
        Alarms acted on so far.
    triggered : bool
        Whether the last :meth:`command` started one.

    Examples
    --------
    >>> guard = Guard(rate_hz=10.0, stop_s=0.2, back_s=0.1, turn_s=0.2)
    >>> flow = np.zeros((4, 5, 2))
    >>> [guard.command((0.3, 0.0), alarm=a, flow=flow) for a in (False, True, False, False,
    ...     False, False, False, False)]  # doctest: +NORMALIZE_WHITESPACE
    [(0.3, 0.0), (0.0, 0.0), (0.0, 0.0), (-0.3, 0.0), (0.0, 0.6), (0.0, 0.6), (0.3, 0.0),
     (0.3, 0.0)]
    >>> guard.interventions, guard.command((-0.3, 0.0), alarm=True, flow=flow)  # reversing
    (1, (-0.3, 0.0))
    """

    rate_hz: float
    stop_s: float = 0.6
    back_s: float = 0.6
    turn_s: float = 1.2
    turn_rate: float = ANGULAR_SPEED
    back_speed: float = LINEAR_SPEED

    def __post_init__(self) -> None:
        times = (self.stop_s, self.back_s, self.turn_s)
        if not (self.rate_hz > 0 and min(times) >= 0 and self.turn_rate > 0):
            raise InvalidParameterError(
                "guard: rate_hz and turn_rate must be positive, stop_s, back_s and turn_s at "
                "least 0"
            )
        self.interventions = 0
        self.triggered = False  # whether the last command() started an intervention
        self._plan: list[tuple[float, float]] = []
        self._forward = 0  # frames sent forward in a row just now

    @property
    def active(self) -> bool:
        """Whether a stop-and-turn is under way."""
        return bool(self._plan)

    def command(
        self, command: tuple[float, float], *, alarm: bool, flow: np.ndarray
    ) -> tuple[float, float]:
        """The command to send this frame, given the operator's and the last alarm.

        Parameters
        ----------
        command : (v, w)
            What the operator asks for.
        alarm : bool
            Whether the last tick's main signal reached its threshold.
        flow : (rows, cols, 2)
            The last tick's grid flow (to choose the side to turn to).
        """
        v, w = float(command[0]), float(command[1])
        if not self._plan and alarm and v > 0:
            self.interventions += 1
            side = away_side(flow)
            n_stop = int(round(self.stop_s * self.rate_hz))
            n_back = min(int(round(self.back_s * self.rate_hz)), self._forward)
            n_turn = int(round(self.turn_s * self.rate_hz))
            self._plan = (
                [(0.0, 0.0)] * n_stop
                + [(-self.back_speed, 0.0)] * n_back
                + [(0.0, side * self.turn_rate)] * n_turn
            )
            self._plan.reverse()  # pop() from the end
            self.triggered = True
        else:
            self.triggered = False
        sent = self._plan.pop() if self._plan else (v, w)
        self._forward = self._forward + 1 if sent[0] > 0 else 0
        return sent
