"""Every collision anticipator honours the one tick interface (anticipation/anticipator.py)."""

from __future__ import annotations

import numpy as np
import pytest

from flowahead.anticipation import FlowForecaster
from flowahead.anticipation.anticipator import (
    ANTICIPATOR_NAMES,
    Anticipator,
    StreamSpec,
    anticipators,
    make_anticipator,
)
from flowahead.errors import DataError, InvalidParameterError

SPEC = StreamSpec.of(15.0, (4, 5), 320, 240)


def _stream(n=720, seed=0):
    """Forward drives that end in a bump, the flow expanding as the wall nears."""
    rng = np.random.default_rng(seed)
    flow = np.zeros((n, 4, 5, 2))
    bump = np.zeros(n, bool)
    xs, ys = SPEC.grid.cell_centres(320, 240)
    for start in range(0, n - 63, 90):
        for k in range(60):  # approach: expansion grows towards contact
            t = start + k
            rate = 0.02 + 0.02 * k / 60
            flow[t, ..., 0] = rate * (xs - 159.5)[None, :]
            flow[t, ..., 1] = rate * (ys - 119.5)[:, None]
        bump[start + 60 : start + 63] = True
    flow += rng.normal(0, 0.05, flow.shape)
    action = np.ones(n, np.int64)
    velocity = np.tile([0.3, 0.0], (n, 1))
    return flow, action, velocity, bump


def test_registry_names_every_anticipator_class():
    assert tuple(anticipators()) == ANTICIPATOR_NAMES
    for name, cls in anticipators().items():
        assert issubclass(cls, Anticipator) and cls.name == name
    with pytest.raises(InvalidParameterError, match="unknown anticipator 'bogus'"):
        make_anticipator("bogus", SPEC)


def _array_level(a, flow, velocity, bump, forecast):
    """The same tick through each class's own array-level call."""
    if a.name in ("looming", "ttc"):
        return a.update_arrays(flow, velocity, bump, forecast=forecast.mean)
    return a.update_components(forecast.activations, forecast.component_ids, bump)


@pytest.mark.parametrize("name", ANTICIPATOR_NAMES)
def test_same_tick_in_signal_in_unit_interval_out(name):
    flow, action, velocity, bump = _stream(450)
    fc = FlowForecaster(3, grid=SPEC.grid)
    a, twin = make_anticipator(name, SPEC), make_anticipator(name, SPEC)
    signals, expected = [], []
    for t in range(len(flow)):
        forecast = fc.step(flow[t], action[t], velocity[t])
        signals.append(a.update(flow[t], action[t], velocity[t], bool(bump[t]), forecast))
        expected.append(_array_level(twin, flow[t], velocity[t], bool(bump[t]), forecast))
    s = np.array(signals)
    assert np.all((s >= 0) & (s <= 1)) and a.signal_ == s[-1]
    np.testing.assert_array_equal(s, expected)
    assert s.max() > s.min()  # it learnt something from the bumps


@pytest.mark.parametrize("name", ANTICIPATOR_NAMES)
def test_signal_learns_nothing(name):
    flow, action, velocity, bump = _stream(300)
    fc = FlowForecaster(3, grid=SPEC.grid)
    a = make_anticipator(name, SPEC)
    forecasts = [fc.step(flow[t], action[t], velocity[t]) for t in range(len(flow))]
    for t in range(200):
        a.update(flow[t], action[t], velocity[t], bool(bump[t]), forecasts[t])
    a.reset()
    first = [a.signal(flow[t], action[t], velocity[t], forecasts[t]) for t in range(200, 300)]
    a.reset()
    again = [a.signal(flow[t], action[t], velocity[t], forecasts[t]) for t in range(200, 300)]
    np.testing.assert_array_equal(first, again)


@pytest.mark.parametrize("name", ANTICIPATOR_NAMES)
def test_missing_forecast_is_a_clear_data_error(name):
    a = make_anticipator(name, SPEC)
    with pytest.raises(DataError, match="forecast"):
        a.update(np.zeros((4, 5, 2)), 1, np.zeros(2), False, None)
