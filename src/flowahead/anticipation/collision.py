"""Collision anticipation by temporal credit assignment over mixture components (the paper).

Every tick the anticipator receives the activations p(j | x_t) of the mixture's components
and whether a bumper is pressed. A *bump* is a press after at least ``min_gap_frames``
ticks released (a bumper flickers while the robot is against an obstacle; re-presses belong
to the same collision). At a bump onset b the last N released ticks t = b - 1 - k
(k = 0..N-1) are credited with the exponential fall-off y_t = decay**k; the credit never
reaches back into the previous contact. Ticks with the bumper pressed are the effect, not
the precursor: they are neither credited nor counted. A component's collision value is its
credit relative to how often it was active (over released ticks),

    value_j = sum_t p(j | x_t) y_t / sum_t p(j | x_t)      in [0, 1],

and the collision signal is the activation-weighted average of the values of the
components active now. The signal of tick t is computed before tick t is learnt, so it is
always a prediction.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from flowahead.anticipation.anticipator import StreamSpec
from flowahead.anticipation.component_table import (
    AnticipatorBase,
    ComponentTable,
    active_components,
)
from flowahead.errors import InvalidParameterError


class CollisionAnticipator(AnticipatorBase):
    """The paper's credit-assignment collision signal (the ``"credit"`` anticipator).

    Parameters
    ----------
    window_frames : int
        N, how many ticks before a bump share its credit (default 30 = 2 s at 15 Hz).
    decay : float
        Fall-off per tick of the credit, in (0, 1] (default 0.955: the credit halves every
        second at 15 Hz, so states 1 to 2 s before contact still earn a third to a half).
    min_activation : float
        Components with p(j | x) below this are not "active" (not credited, not averaged).
    threshold : float
        Alarm when the signal reaches it.
    min_gap_frames : int
        Released ticks needed before a press counts as a new bump (default 15 = 1 s at
        15 Hz); 0 makes every rising edge a bump.

    Examples
    --------
    Component 8 was active two ticks before a bump, component 7 one tick before it:

    >>> ca = CollisionAnticipator(window_frames=3, decay=0.5)
    >>> ids = np.array([7, 8])
    >>> _ = ca.update_components(np.array([0.0, 1.0]), ids, bump=False)
    >>> _ = ca.update_components(np.array([1.0, 0.0]), ids, bump=False)
    >>> _ = ca.update_components(np.array([1.0, 0.0]), ids, bump=True)
    >>> float(ca.update_components(np.array([0.0, 1.0]), ids, bump=False))
    0.5

    In a control loop it takes the tick and the forecaster's output (see
    :mod:`flowahead.anticipation.anticipator`):
    ``ca.update(flow, action, velocity, bump, forecaster.step(flow, action, velocity))``.
    """

    name = "credit"

    def __init__(
        self,
        window_frames: int = 30,
        decay: float = 0.955,
        *,
        min_activation: float = 0.01,
        threshold: float = 0.5,
        min_gap_frames: int = 15,
    ) -> None:
        if window_frames < 1:
            raise InvalidParameterError(f"window_frames must be at least 1, got {window_frames}")
        if not 0.0 < decay <= 1.0:
            raise InvalidParameterError(f"decay must be in (0, 1], got {decay}")
        self.window_frames = int(window_frames)
        self.decay = float(decay)
        self._init_common(min_activation, threshold, min_gap_frames)
        self._table = ComponentTable(("credit", "frequency"))
        # Released ticks since the last contact: (slots, activations)
        self._recent: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=self.window_frames)
        self.n_bumps_ = 0

    @classmethod
    def for_rate(
        cls,
        rate_hz: float,
        *,
        window_s: float = 2.0,
        half_life_s: float = 1.0,
        min_gap_s: float = 1.0,
        **options: float,
    ) -> CollisionAnticipator:
        """An anticipator whose time scales are given in seconds at ``rate_hz``.

        Defaults: credit over the last 2 s, halving every second, and a new bump only after
        1 s released (the bumper flickers while in contact).
        """
        return cls(
            window_frames=max(1, int(round(window_s * rate_hz))),
            decay=0.5 ** (1.0 / (half_life_s * rate_hz)),
            min_gap_frames=int(round(min_gap_s * rate_hz)),
            **options,
        )

    @classmethod
    def for_stream(cls, spec: StreamSpec, **options: Any) -> CollisionAnticipator:
        """:meth:`for_rate` at the stream's rate."""
        return cls.for_rate(spec.rate_hz, **options)

    def reset(self) -> None:
        """A new recording: no credit reaches back into the previous one."""
        self._recent.clear()
        self._released = None

    def values(self, component_ids: np.ndarray) -> np.ndarray:
        """Collision value of each component id (0 for components never active)."""
        ids = np.asarray(component_ids, dtype=np.int64)
        credit = self._table.get("credit", ids)
        freq = self._table.get("frequency", ids)
        return np.divide(credit, freq, out=np.zeros_like(credit), where=freq > 0)

    def component_signal(self, activations: np.ndarray, component_ids: np.ndarray) -> float:
        """Activation-weighted mean value of the active components, in [0, 1]."""
        ids, p = active_components(activations, component_ids, self.min_activation)
        if ids.size == 0:
            return 0.0
        return float(np.clip(p @ self.values(ids), 0.0, 1.0))

    def update_components(
        self, activations: np.ndarray, component_ids: np.ndarray, bump: bool
    ) -> float:
        """Signal for this tick (from what was learnt before it), then learn the tick.

        Parameters
        ----------
        activations : (K,) float
            p(j | x_t) of the mixture's components.
        component_ids : (K,) int
            Their stable ids.
        bump : bool
            Whether a bumper is pressed at this tick.

        Returns
        -------
        float
            The collision signal in [0, 1].
        """
        self.signal_ = self.component_signal(activations, component_ids)
        ids, p = active_components(activations, component_ids, self.min_activation)
        if bump:
            if is_bump_onset(self._released, self.min_gap_frames):
                self.n_bumps_ += 1
                credit = self._table.column("credit")
                for k, (slots, q) in enumerate(reversed(self._recent)):
                    np.add.at(credit, slots, q * self.decay**k)
            self._recent.clear()
            self._released = 0
            return self.signal_
        slots = self._table.slots(ids)
        np.add.at(self._table.column("frequency"), slots, p)
        self._recent.append((slots, p))
        if self._released is not None:
            self._released += 1
        return self.signal_


def is_bump_onset(released: int | None, min_gap_frames: int) -> bool:
    """Whether a press after ``released`` released ticks (None: never pressed) is a new bump."""
    return released is None or released >= max(min_gap_frames, 1)


def alarms(signal: np.ndarray, threshold: float) -> np.ndarray:
    """Boolean alarm per tick: signal >= threshold."""
    return np.asarray(signal, dtype=np.float64) >= threshold
