"""PredictiveCalibration: the tails and the width of a predictive density, chosen online by
the log score of outcomes not yet learnt.

A Gaussian mixture learnt online is too sure of itself away from its components' centres:
its errors have heavier tails than a Gaussian's (a jolt, a turn begun a frame early, flow
noise on a textureless wall), so outcomes it did not expect land many standard deviations
out, and its 90% central intervals hold fewer than 90% of new outcomes. Widening every
component (one factor on the standard deviations) buys coverage at the price of density
where the forecast is right; making every component a Student t with the same covariance
keeps the centre and thickens the tails. On tuning world 10 (0.4 s delay, 10 learning
minutes, 3 held out) the held-out mean log-likelihood per frame, in scaled units, was 64.2
for the Gaussian mixture at its best width factor (0.9) and 69.4 for Student t components
with 5 degrees of freedom, the 90% intervals covering 90% in both (measurements:
anticipation.forecaster's docstring).

The calibration keeps, for every (degrees of freedom, width factor) pair on a grid
(:data:`DOFS` x :data:`SPREADS`), the log density of each scored outcome under the
predictive so modified, summed with a decay of 2^(-1 / half_life) per outcome; the pair
with the highest sum is used (the log score is a proper scoring rule: its expectation is
highest for the true density, so the choice is not traded against coverage). Outcomes are
scored prequentially by the caller, before the model learns them, which is what a held-out
outcome is to the model. Until ``min_scored`` outcomes the density is the mixture's own
(Gaussian, factor 1).

FlowForecaster uses it for its predictive density (anticipation.forecaster).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from flowahead.errors import InvalidParameterError

#: Degrees of freedom scored (inf: Gaussian components; above 2, for the covariance to be
#: finite).
DOFS = np.array([np.inf, 30.0, 10.0, 5.0, 3.0, 2.5, 2.2])
#: Width factors scored, log-spaced from 0.5 to 2 (1 among them).
SPREADS = np.geomspace(0.5, 2.0, 13)
#: Every (dof, spread) pair, as two aligned arrays.
PAIR_DOFS, PAIR_SPREADS = (a.ravel() for a in np.meshgrid(DOFS, SPREADS, indexing="ij"))


class PredictiveCalibration:
    """Online choice of the predictive density's tails (dof) and width (spread) by log score.

    Parameters
    ----------
    half_life : float
        Number of scored outcomes after which one counts half.
    min_scored : int
        Gaussian components at factor 1 until this many outcomes are scored.

    Attributes
    ----------
    dof_ : float
        Degrees of freedom of every component's Student t (inf: Gaussian).
    spread_ : float
        Factor on every component's standard deviations.
    n_scored_ : int
        Outcomes scored so far.

    Examples
    --------
    Outcomes from a Student t with 4 degrees of freedom and unit variance, forecast by a
    unit Gaussian: the t with about that many degrees of freedom and factor about 1 scores
    best.

    >>> from flowahead.mixture.numerics import log_student
    >>> rng = np.random.default_rng(0)
    >>> cal = PredictiveCalibration(half_life=1e9)
    >>> for _ in range(2000):
    ...     r = rng.standard_t(4, size=3) / np.sqrt(2.0)
    ...     d2 = (r**2).sum() / PAIR_SPREADS**2
    ...     logdet = 6 * np.log(PAIR_SPREADS)
    ...     cal.learn_one([log_student(d2[i], logdet[i], 3, PAIR_DOFS[i]) for i in range(d2.size)])
    >>> cal.dof_, round(cal.spread_, 2)
    (5.0, 1.0)
    """

    def __init__(self, half_life: float = 100.0, min_scored: int = 30):
        if not half_life > 0:
            raise InvalidParameterError(f"half_life must be positive, got {half_life}")
        if not min_scored >= 1:
            raise InvalidParameterError(f"min_scored must be at least 1, got {min_scored}")
        self.half_life = float(half_life)
        self.min_scored = int(min_scored)
        self._decay = 2.0 ** (-1.0 / self.half_life)
        self.n_scored_ = 0
        self._scores = np.zeros(PAIR_DOFS.size)  # decayed log score of each pair

    def learn_one(self, log_density: Any) -> None:
        """Score one outcome: its log predictive density under each (PAIR_DOFS[i],
        PAIR_SPREADS[i]); an outcome with a non-finite score is skipped."""
        ll = np.asarray(log_density, dtype=np.float64).ravel()
        if ll.size != PAIR_DOFS.size:
            raise InvalidParameterError(
                f"log_density must hold {PAIR_DOFS.size} numbers, one per (dof, spread) "
                f"pair; got {ll.size}"
            )
        if not np.isfinite(ll).all():
            return
        self._scores = self._decay * self._scores + ll
        self.n_scored_ += 1

    def _best(self) -> int | None:
        return None if self.n_scored_ < self.min_scored else int(np.argmax(self._scores))

    @property
    def dof_(self) -> float:
        best = self._best()
        return float("inf") if best is None else float(PAIR_DOFS[best])

    @property
    def spread_(self) -> float:
        best = self._best()
        return 1.0 if best is None else float(PAIR_SPREADS[best])

    def state_arrays(self) -> dict[str, np.ndarray]:
        """The whole state as arrays (from_state_arrays inverts it)."""
        return {
            "half_life": np.array(self.half_life),
            "min_scored": np.array(self.min_scored),
            "n_scored": np.array(self.n_scored_),
            "scores": self._scores.copy(),
        }

    @classmethod
    def from_state_arrays(cls, state: dict[str, np.ndarray]) -> PredictiveCalibration:
        cal = cls(float(state["half_life"]), int(state["min_scored"]))
        cal.n_scored_ = int(state["n_scored"])
        cal._scores = np.asarray(state["scores"], dtype=np.float64).copy()
        return cal
