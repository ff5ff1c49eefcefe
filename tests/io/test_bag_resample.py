"""Zero-order hold, bump latching and the frame clock against brute-force references."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from flowahead.io.bag_resample import frame_clock, hold, latch_bumps

times = st.lists(st.integers(0, 1000), min_size=0, max_size=30).map(sorted)
frames = st.lists(st.integers(0, 1000), min_size=1, max_size=30, unique=True).map(sorted)


@given(times, frames, st.data())
def test_hold_is_the_last_value_at_or_before(events, frame_t, data):
    values = data.draw(st.lists(st.integers(-50, 50), min_size=len(events), max_size=len(events)))
    got = hold(np.array(events, dtype=np.int64), np.array(values), np.array(frame_t), before=-99)
    for n, t in enumerate(frame_t):
        earlier = [v for e, v in zip(events, values, strict=True) if e <= t]
        assert got[n] == (earlier[-1] if earlier else -99)


@given(frames, frames, st.data())  # distinct event times: every press lasts a while
def test_latched_bump_is_pressed_somewhere_in_the_frame_interval(events, frame_t, data):
    pressed = data.draw(st.lists(st.booleans(), min_size=len(events), max_size=len(events)))
    got = latch_bumps(np.array(events, dtype=np.int64), np.array(pressed), np.array(frame_t))

    def state(t):  # after every event at or before t
        earlier = [p for e, p in zip(events, pressed, strict=True) if e <= t]
        return earlier[-1] if earlier else False

    for n, t in enumerate(frame_t):
        # Events fall on integers, so sampling (t0, t1] every half unit sees every state.
        start = 2 * frame_t[n - 1] + 1 if n else 2 * t
        assert got[n] == any(state(h / 2) for h in range(start, 2 * t + 1)), (n, t)


def test_frame_clock_ticks_and_sources():
    image_ns = np.array([0, 100, 180, 330, 400]) * 10**6
    ticks, source = frame_clock(image_ns, rate_hz=8.0)  # 125 ms
    np.testing.assert_array_equal(ticks, np.array([0, 125, 250, 375]) * 10**6)
    np.testing.assert_array_equal(source, [0, 1, 2, 3])
    same, every = frame_clock(image_ns)
    np.testing.assert_array_equal(same, image_ns)
    np.testing.assert_array_equal(every, np.arange(5))


def test_press_and_release_at_one_instant_still_marks_the_frame():
    bump = latch_bumps(np.array([15, 15]), np.array([True, False]), np.array([10, 20, 30]))
    np.testing.assert_array_equal(bump, [False, True, False])


def test_hold_with_timeout_and_no_events_gives_the_before_value():
    got = hold(
        np.array([], dtype=np.int64),
        np.zeros((0, 2)),
        np.array([5, 9]),
        before=[1.0, 2.0],
        timeout_ns=3,
        stale=[0.0, 0.0],
    )
    np.testing.assert_array_equal(got, [[1.0, 2.0], [1.0, 2.0]])


def test_hold_with_timeout_replaces_stale_values():
    got = hold(
        np.array([0, 10]),
        np.array([1, 2]),
        np.array([0, 3, 4, 10, 14, 15]),
        before=-1,
        timeout_ns=4,
        stale=0,
    )
    np.testing.assert_array_equal(got, [1, 1, 1, 2, 2, 0])


def test_gaps_are_steps_beyond_two_and_a_half_median_periods_or_max_gap():
    from flowahead.io.bag_resample import find_gaps, segmented_clock

    t = np.array([0, 100, 200, 300, 520, 620, 2000, 2100]) * 10**6  # ms -> ns
    assert find_gaps(t).tolist() == [6]  # 220 ms is < 2.5 x 100 ms; 1380 ms is a pause
    assert find_gaps(t, max_gap_s=0.2).tolist() == [4, 6]
    ticks, source, segment = segmented_clock(t, rate_hz=10.0)
    assert segment.tolist() == [0] * 7 + [1] * 2
    assert (np.diff(ticks)[segment[1:] == segment[:-1]] == 10**8).all()
    assert source.tolist() == [0, 1, 2, 3, 3, 3, 4, 6, 7]  # ticks up to each stretch's last image
