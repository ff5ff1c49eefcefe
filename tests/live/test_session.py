"""The live Session against the offline engine, and its online choices.

Independent truth: ``evaluation.protocols.run_stream`` drives a forecaster and the
anticipators along a Recording for the pipeline; fed the same Recording tick by tick, a
Session must give the same forecasts and signals. The online thresholds must be the ones
``collision_metrics.choose_threshold`` picks on the signals seen so far.
"""

from __future__ import annotations

import numpy as np
import pytest

from flowahead.anticipation import FlowForecaster
from flowahead.anticipation.anticipator import ANTICIPATOR_NAMES, StreamSpec, make_anticipator
from flowahead.camera import Intrinsics
from flowahead.errors import DataError, InvalidParameterError
from flowahead.evaluation.collision_metrics import (
    best_by_pr_auc,
    bump_onsets,
    choose_threshold,
    pr_auc,
)
from flowahead.evaluation.example_data import example_recording
from flowahead.evaluation.protocols import run_stream
from flowahead.io import Recording
from flowahead.live import Session

NAMES = ANTICIPATOR_NAMES
#: The fed session's prior time to contact (s): the example recording's flow expands
#: slowly (median rate 0.026 / s), so a long one that some of its ticks reach.
PRIOR_S = 30.0


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    path = example_recording(tmp_path_factory.mktemp("live") / "robot.h5", n=700)
    return Recording.load(path)


@pytest.fixture(scope="module")
def fed(recording):
    """A Session (thresholds re-chosen every 20 s) fed the whole Recording, and its ticks."""
    session = _session(recording, rethreshold_s=20.0, prior_time_to_contact_s=PRIOR_S)
    return session, _feed(session, recording)


def _session(rec: Recording, **options) -> Session:
    a = rec.attrs
    return Session(
        rate_hz=rec.rate_hz,
        width=int(a["width"]),
        height=int(a["height"]),
        horizon=7,
        grid=rec.grid,
        camera=Intrinsics.from_attrs(a),
        **options,
    )


def _feed(session: Session, rec: Recording):
    return [
        session.step_flow(
            rec.flow[t],
            rec.command[t],
            rec.velocity[t],
            bool(rec.bump[t]),
            action=int(rec.action[t]),
        )
        for t in range(rec.n_frames)
    ]


def test_session_on_a_recorded_stream_gives_the_engines_forecasts_and_signals(recording, fed):
    rec = recording
    spec = StreamSpec.of_recording(rec)
    offline = FlowForecaster(7, grid=rec.grid)
    ants = {name: make_anticipator(name, spec) for name in NAMES}
    trace = run_stream(offline, rec, anticipators=ants, score=False, progress=False)
    _, ticks = fed
    live = np.array([t.forecast.mean for t in ticks])
    scored = np.isfinite(trace.prediction).all(axis=(1, 2, 3))
    assert scored.sum() > 600
    np.testing.assert_allclose(live[scored], trace.prediction[scored], rtol=1e-12, atol=1e-12)
    for name in NAMES:
        np.testing.assert_allclose([t.danger[name] for t in ticks], trace.signals[name])
    assert [t.n_components for t in ticks] == trace.n_components.tolist()


def test_thresholds_are_learnt_online_from_the_signals_so_far(recording, fed):
    rec = recording
    session, ticks = fed
    every = session.rethreshold_frames
    last = (rec.n_frames // every) * every  # the last re-choice saw frames [0, last)
    for name in NAMES:
        signal = np.array([t.danger[name] for t in ticks[:last]])
        expected = choose_threshold(signal, rec.bump[:last], rec.rate_hz)
        assert session.thresholds[name] == pytest.approx(expected)
    # before the first bumps only ttc, whose ranking is the physics', has a threshold
    assert {k: v for k, v in ticks[0].thresholds.items() if k != "ttc"} == {
        name: np.inf for name in NAMES if name != "ttc"
    }


class _Silent:
    """An anticipator that has learnt nothing: its signal is 0 at every tick."""

    def __init__(self, inner):
        self.inner = inner

    def update(self, *args) -> float:
        self.inner.update(*args)
        return 0.0

    def __getattr__(self, name):
        return getattr(self.inner, name)


def test_a_signal_that_never_rose_keeps_no_threshold(recording):
    # Regression (a live run whose credit and td thresholds were 5e-324, the smallest
    # positive float, after a window where their signal was 0 everywhere: any later rise
    # alarmed). A signal that never rose outside contact sets no threshold; the others
    # are learnt as before.
    session = _session(recording, rethreshold_s=20.0, prior_time_to_contact_s=PRIOR_S)
    session.anticipators["td"] = _Silent(session.anticipators["td"])
    ticks = _feed(session, recording)
    assert session.thresholds_learnt
    assert session.thresholds["td"] == np.inf
    last = (recording.n_frames // session.rethreshold_frames) * session.rethreshold_frames
    signal = np.array([t.danger["credit"] for t in ticks[:last]])
    expected = choose_threshold(signal, recording.bump[:last], recording.rate_hz)
    assert 0 < session.thresholds["credit"] == pytest.approx(expected)


def test_before_thresholds_are_learnt_ttc_alarms_at_the_prior_time_to_contact(recording, fed):
    # Independent truth: the expansion rate of the flow now and of the forecast, computed
    # by a fresh ExpansionFeatures; the alarm must be exactly "contact within the prior".
    from flowahead.anticipation.ttc import ExpansionFeatures

    _, ticks = fed
    rec = recording
    cam = Intrinsics.from_attrs(rec.attrs)
    feats = ExpansionFeatures(
        rec.grid,
        int(rec.attrs["width"]),
        int(rec.attrs["height"]),
        cam.cx,
        cam.cy,
        rec.rate_hz,
        use_forecast=True,
    )
    first = next(t for t in ticks if np.isfinite(t.thresholds["credit"])).frame
    assert 0 < first < len(ticks)
    rates = np.array(
        [feats.step(t.flow, rec.velocity[t.frame], t.forecast.mean)[0] for t in ticks[:first]]
    )
    early = ticks[:first]
    assert {t.main for t in early} == {"ttc"}
    alarms = np.array([t.alarm for t in early])
    expected = rates >= 1.0 / PRIOR_S
    np.testing.assert_array_equal(alarms, expected)
    assert 0 < alarms.sum() < alarms.size  # the prior rule alarms, and not always
    unprimed = _session(recording, prior_time_to_contact_s=None)
    assert not any(
        unprimed.step_flow(rec.flow[t], rec.command[t], rec.velocity[t], False).alarm
        for t in range(first)
    )


def test_censor_hides_the_recent_stretch_from_the_threshold_choice(recording):
    rec = recording
    session = _session(rec)
    for t in range(120):
        session.step_flow(rec.flow[t], rec.command[t], rec.velocity[t], bool(rec.bump[t]))
    session.censor()
    hidden = np.asarray(session._history.hidden)
    n = int(round(3.0 * rec.rate_hz))
    assert hidden[-n:].all() and not hidden[:-n].any()


def test_the_main_anticipator_is_chosen_on_the_ticks_before_the_first_intervention(recording):
    # After a guarded stop the main anticipator's alarms have removed the bumps that
    # would prove it right, so the comparison that chose it is over: the main stays the
    # one the ticks before the first intervention choose (PR-AUC over those ticks).
    rec = recording
    stream = [t % rec.n_frames for t in range(2 * rec.n_frames)]
    first_stop = rec.n_frames  # one guarded stop, here
    censored = _session(rec, rethreshold_s=10.0, prior_time_to_contact_s=None)
    free = _session(rec, rethreshold_s=10.0, prior_time_to_contact_s=None)
    ticks = []
    for n, t in enumerate(stream):
        if n == first_stop:
            censored.censor()
        args = (rec.flow[t], rec.command[t], rec.velocity[t], bool(rec.bump[t]))
        censored.step_flow(*args, action=int(rec.action[t]))
        ticks.append(free.step_flow(*args, action=int(rec.action[t])))
    end = first_stop - int(round(3.0 * rec.rate_hz))  # the stop hides its last 3 s
    before = np.asarray(rec.bump[stream][:end], dtype=bool)
    aucs = {
        name: pr_auc(np.array([tick.danger[name] for tick in ticks[:end]]), before, rec.rate_hz)
        for name in NAMES
    }
    assert censored.main == best_by_pr_auc(aucs)
    # the session without the stop, which sees every outcome, goes on choosing (here
    # another), as the censored one would on the ticks the stop left visible
    assert free.main != censored.main


def test_bad_input_is_refused_in_one_error():
    session = Session(rate_hz=15.0, width=64, height=48, horizon=3)
    with pytest.raises(DataError, match="64x48"):
        session.step(np.zeros((10, 10, 3), np.uint8), (0.3, 0.0), (0.3, 0.0), False)
    with pytest.raises(InvalidParameterError, match="main anticipator"):
        Session(rate_hz=15.0, width=64, height=48, main="radar")
    with pytest.raises(DataError, match="flow must be"):
        session.step_flow(np.zeros((2, 2, 2)), (0.3, 0.0), (0.3, 0.0), False)


def test_a_window_mostly_censored_keeps_the_thresholds(recording):
    # Censored ticks are those the guard acted on, where the signal was high: without
    # them the false alarms are under-counted, so a mostly censored window must not move
    # the thresholds (each stop would otherwise lower them and bring more stops).
    rec = recording
    options = {"rethreshold_s": 10.0, "threshold_window_s": 20.0, "min_bumps": 1}
    every, window = 150, 300  # frames at 15 Hz
    stream = [(t % rec.n_frames) for t in range(2 * rec.n_frames)]
    guarded = _session(rec, **options)
    before = None
    for n, t in enumerate(stream):
        if n >= 600 and n % 30 == 0:  # from frame 600 on, a guarded stop every 2 s
            guarded.censor()
        guarded.step_flow(
            rec.flow[t],
            rec.command[t],
            rec.velocity[t],
            bool(rec.bump[t]),
            action=int(rec.action[t]),
        )
        if n == 599:  # the last choice before the stops (window 300-599: the bump at 590)
            before = dict(guarded.thresholds)
    assert all(np.isfinite(v) for v in before.values())
    assert guarded.thresholds == before
    last = (len(stream) // every) * every
    hidden = np.asarray(guarded._history.hidden[last - window : last])
    assert hidden.mean() > 0.5  # the last choice saw a mostly censored window
    # and held a bump, so without the rule it would have chosen again
    assert bump_onsets(rec.bump[stream][last - window : last], rec.rate_hz, 1.0).size >= 1
