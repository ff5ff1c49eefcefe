"""A TD(lambda) collision value over mixture-component activations (Horde-style GVF).

The question asked of the stream is "how soon is the next bump?": a general value function
with cumulant 1 and termination at a bump onset, discount gamma otherwise, so its true value
is E[gamma**(ticks until the next bump)] in [0, 1]. As in the credit assignment, a bump is a
press after at least ``min_gap_frames`` released ticks; ticks with the bumper pressed are
not learnt from (every press ends the episode; a re-press of the same contact with cumulant
0, since it is no new bump). Features are the activations p(j | x_t) of
the active components (renormalised to sum to one), so the linear value
v(x) = sum_j p(j | x) w_j stays in [0, 1] when the weights do (they are clipped). Learning is
linear TD(lambda) with accumulating eligibility traces; components created later start with
weight 0, pruned ones are never looked up again.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from flowahead.anticipation.anticipator import StreamSpec
from flowahead.anticipation.collision import is_bump_onset
from flowahead.anticipation.component_table import (
    AnticipatorBase,
    ComponentTable,
    active_components,
)
from flowahead.errors import InvalidParameterError


class TDCollisionValue(AnticipatorBase):
    """Collision signal learnt by TD(lambda) over component activations (``"td"``).

    Parameters
    ----------
    gamma : float
        Discount per tick (default 0.965: horizon 1 / (1 - gamma) of about 2 s at 15 Hz, a
        bump 1 s ahead is worth 0.59).
    lam : float
        Trace decay lambda in [0, 1].
    alpha : float
        Step size (features sum to one, so this is also the normalised step size).
    min_activation : float
        Components with p(j | x) below this are ignored.
    threshold : float
        Alarm when the signal reaches it.
    min_gap_frames : int
        Released ticks needed before a press counts as a new bump (15 = 1 s at 15 Hz).

    Examples
    --------
    Component 2 is always active just before a bump, component 1 two ticks earlier: the
    value learns how near the bump each is (gamma ** ticks to go).

    >>> td = TDCollisionValue(gamma=0.5, lam=0.0, alpha=0.5, min_gap_frames=0)
    >>> ids = np.array([0, 1, 2])
    >>> for _ in range(200):
    ...     for state, bump in ((0, False), (1, False), (2, False), (0, True)):
    ...         _ = td.update_components(np.eye(3)[state], ids, bump)
    >>> [round(td.component_signal(np.eye(3)[s], ids), 2) for s in (1, 2)]
    [0.5, 1.0]
    """

    name = "td"

    def __init__(
        self,
        gamma: float = 0.965,
        lam: float = 0.8,
        alpha: float = 0.1,
        *,
        min_activation: float = 0.01,
        threshold: float = 0.5,
        min_gap_frames: int = 15,
    ) -> None:
        for name, value in (("gamma", gamma), ("lam", lam)):
            if not 0.0 <= value <= 1.0:
                raise InvalidParameterError(f"{name} must be in [0, 1], got {value}")
        if not 0.0 < alpha <= 1.0:
            raise InvalidParameterError(f"alpha must be in (0, 1], got {alpha}")
        self.gamma = float(gamma)
        self.lam = float(lam)
        self.alpha = float(alpha)
        self._init_common(min_activation, threshold, min_gap_frames)
        self._table = ComponentTable(("weight", "trace"))
        self._prev: tuple[np.ndarray, np.ndarray] | None = None

    @classmethod
    def for_rate(
        cls, rate_hz: float, *, horizon_s: float = 2.0, min_gap_s: float = 1.0, **options: float
    ) -> TDCollisionValue:
        """A TD value whose horizon 1 / (1 - gamma) and bump gap are given in seconds."""
        return cls(
            gamma=1.0 - 1.0 / (horizon_s * rate_hz),
            min_gap_frames=int(round(min_gap_s * rate_hz)),
            **options,
        )

    @classmethod
    def for_stream(cls, spec: StreamSpec, **options: Any) -> TDCollisionValue:
        """:meth:`for_rate` at the stream's rate."""
        return cls.for_rate(spec.rate_hz, **options)

    def reset(self) -> None:
        """A new recording: no TD transition or eligibility spans two recordings."""
        self._prev = None
        self._released = None
        self._table.column("trace")[:] = 0.0

    def component_signal(self, activations: np.ndarray, component_ids: np.ndarray) -> float:
        """v(x) for the given activations, in [0, 1]."""
        ids, p = active_components(activations, component_ids, self.min_activation)
        if ids.size == 0:
            return 0.0
        return float(np.clip(p @ self._table.get("weight", ids), 0.0, 1.0))

    def update_components(
        self, activations: np.ndarray, component_ids: np.ndarray, bump: bool
    ) -> float:
        """Signal for this tick (before learning), then one TD(lambda) step.

        The transition from the previous tick to this one has cumulant 1 and ends the
        episode at a bump onset, cumulant 0 and ends it at a re-press of the same contact,
        otherwise cumulant 0 and discount gamma. Pressed ticks start no transition.
        """
        ids, p = active_components(activations, component_ids, self.min_activation)
        slots = self._table.slots(ids)
        w = self._table.column("weight")
        trace = self._table.column("trace")
        v_now = float(np.clip(p @ w[slots], 0.0, 1.0)) if ids.size else 0.0
        self.signal_ = v_now
        if bump:
            target = 1.0 if is_bump_onset(self._released, self.min_gap_frames) else 0.0
            self._released = 0
        else:
            target = self.gamma * v_now
            if self._released is not None:
                self._released += 1
        if self._prev is not None:
            prev_slots, prev_p = self._prev
            v_prev = float(prev_p @ w[prev_slots])
            w += self.alpha * (target - v_prev) * trace
            np.clip(w, 0.0, 1.0, out=w)
        if bump:
            trace[:] = 0.0  # the episode ended: nothing before it is credited again
            self._prev = None
            return v_now
        trace *= self.gamma * self.lam
        np.add.at(trace, slots, p)
        self._prev = (slots, p)
        return v_now
