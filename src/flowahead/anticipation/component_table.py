"""Per-component numbers keyed by the mixture's stable component ids.

Components are created and pruned while the mixture learns, so anything kept per component
(collision credit, activation counts, TD weights) is stored by id, in arrays that grow as
new ids appear. Pruned ids simply stop being looked up.
"""

from __future__ import annotations

from abc import abstractmethod

import numpy as np

from flowahead.anticipation.anticipator import Anticipator, needs_forecast
from flowahead.errors import DataError, InvalidParameterError


class ComponentTable:
    """Columns of float64 numbers, one row per component id ever seen.

    Parameters
    ----------
    columns : tuple of str
        Names of the per-component numbers, all starting at 0.
    """

    def __init__(self, columns: tuple[str, ...]) -> None:
        self.columns = columns
        self._slot: dict[int, int] = {}
        self._data = np.zeros((len(columns), 16))

    def __len__(self) -> int:
        return len(self._slot)

    def slots(self, ids: np.ndarray) -> np.ndarray:
        """Row numbers of ``ids``, creating rows for new ids."""
        out = np.empty(len(ids), dtype=np.int64)
        for i, cid in enumerate(np.asarray(ids, dtype=np.int64).tolist()):
            slot = self._slot.get(cid)
            if slot is None:
                slot = len(self._slot)
                self._slot[cid] = slot
                if slot >= self._data.shape[1]:
                    grown = np.zeros((len(self.columns), 2 * self._data.shape[1]))
                    grown[:, : self._data.shape[1]] = self._data
                    self._data = grown
            out[i] = slot
        return out

    def column(self, name: str) -> np.ndarray:
        """The live array of one column (index it with slots())."""
        return self._data[self.columns.index(name)]

    def get(self, name: str, ids: np.ndarray) -> np.ndarray:
        """Values of a column for ``ids`` (0 for ids never seen)."""
        col = self.column(name)
        return np.array([col[self._slot[c]] if c in self._slot else 0.0 for c in ids.tolist()])

    def state(self) -> dict[str, np.ndarray]:
        """Arrays to save: ids in slot order and the data."""
        ids = np.array(sorted(self._slot, key=self._slot.__getitem__), dtype=np.int64)
        return {"ids": ids, "data": self._data[:, : len(ids)].copy()}

    def load_state(self, state: dict[str, np.ndarray]) -> None:
        """Inverse of state()."""
        ids = np.asarray(state["ids"], dtype=np.int64)
        self._slot = {int(c): i for i, c in enumerate(ids.tolist())}
        self._data = np.zeros((len(self.columns), max(16, 2 * len(ids))))
        self._data[:, : len(ids)] = state["data"]


def active_components(
    activations: np.ndarray, component_ids: np.ndarray, min_activation: float
) -> tuple[np.ndarray, np.ndarray]:
    """Ids and renormalised activations of the components with p(j|x) >= min_activation.

    Falls back to the single most active component, so a signal is always defined while the
    mixture has components; returns empty arrays when it has none or p is not finite.
    """
    p = np.asarray(activations, dtype=np.float64).ravel()
    ids = np.asarray(component_ids, dtype=np.int64).ravel()
    if p.shape != ids.shape:
        raise DataError(
            f"activations ({p.shape[0]}) and component_ids ({ids.shape[0]}) differ in length"
        )
    ok = np.isfinite(p)
    if not ok.any() or p[ok].sum() <= 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0)
    p = np.where(ok, p, 0.0)
    keep = p >= min_activation
    if not keep.any():
        keep = p == p.max()
    return ids[keep], p[keep] / p[keep].sum()


class AnticipatorBase(Anticipator):
    """What the anticipators over component activations share: they read the forecast's
    activations p(j | x_t) and component ids, and stream over arrays."""

    min_activation: float

    def _init_common(self, min_activation: float, threshold: float, min_gap_frames: int) -> None:
        """Check and set the settings every anticipator has; start with no press seen."""
        if min_gap_frames < 0:
            raise InvalidParameterError(f"min_gap_frames must be at least 0, got {min_gap_frames}")
        self.min_activation = float(min_activation)
        self.threshold = float(threshold)
        self.min_gap_frames = int(min_gap_frames)
        self._released: int | None = None  # released ticks since the last press
        self.signal_ = 0.0

    @abstractmethod
    def update_components(
        self, activations: np.ndarray, component_ids: np.ndarray, bump: bool
    ) -> float:
        """Signal from the activations (what was learnt before), then learn the tick."""

    @abstractmethod
    def component_signal(self, activations: np.ndarray, component_ids: np.ndarray) -> float:
        """Signal from the activations, learning nothing."""

    def update(self, flow, action, velocity, bump, forecast=None) -> float:
        """The tick interface: reads ``forecast.activations`` and ``forecast.component_ids``."""
        f = needs_forecast(forecast, type(self).__name__)
        return self.update_components(f.activations, f.component_ids, bool(bump))

    def signal(self, flow, action, velocity, forecast=None) -> float:
        """The tick interface without learning."""
        f = needs_forecast(forecast, type(self).__name__)
        return self.component_signal(f.activations, f.component_ids)

    def run(
        self, activations: list[np.ndarray], component_ids: list[np.ndarray], bump: np.ndarray
    ) -> np.ndarray:
        """update_components() along a stream; returns the (n,) signals."""
        return np.array(
            [
                self.update_components(a, c, bool(b))
                for a, c, b in zip(activations, component_ids, bump, strict=True)
            ]
        )
