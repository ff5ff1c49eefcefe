"""Report figures on synthetic arrays: what is drawn matches counts computed independently."""

from __future__ import annotations

import numpy as np
import pytest
from matplotlib.collections import PathCollection, PolyCollection
from matplotlib.quiver import Quiver

from flowahead.evaluation import figures as F
from flowahead.evaluation.figure_data import floor_vertical_flow


def _points_drawn(ax) -> int:
    return sum(len(c.get_offsets()) for c in ax.collections if isinstance(c, PathCollection))


def test_odometry_of_a_constant_turn_is_a_circle():
    v, w, rate = 0.3, 0.5, 15.0
    xy = F.integrate_odometry(np.tile([v, w], (600, 1)), rate)
    radius = v / w
    dist = np.hypot(xy[:, 0], xy[:, 1] - radius)  # left turn: centre at (0, R)
    np.testing.assert_allclose(dist, radius, rtol=2e-3)
    np.testing.assert_allclose(xy[0], [0.0, 0.0])


def test_floor_vertical_flow_is_a_nan_aware_mean_of_the_bottom_rows():
    rng = np.random.default_rng(0)
    flow = rng.normal(size=(50, 4, 5, 2))
    flow[3, 3, 2, 1] = np.nan
    flow[4, 2:, :, 1] = np.nan
    got = floor_vertical_flow(flow, 2)
    for n in range(50):
        vals = [flow[n, r, c, 1] for r in (2, 3) for c in range(5) if np.isfinite(flow[n, r, c, 1])]
        assert (np.isnan(got[n]) and not vals) or got[n] == pytest.approx(np.mean(vals))


def test_conditional_change_draws_exactly_the_pairs_in_each_region():
    rng = np.random.default_rng(1)
    n = 300
    flow = rng.normal(0, 1, (n, 2, 3, 2))
    action = rng.integers(0, 5, n)
    regions = [(-0.5, -0.5, 0.5, 0.5), (0.5, 0.5, 2.0, 2.0)]
    cells = np.zeros((2, 3), bool)
    cells[1] = True
    fig = F.conditional_change_figure(
        flow, action, regions, horizons=(1, 4), cells=cells, max_points=10**6
    )
    axes = np.array(fig.axes[:4]).reshape(2, 2)
    for i, (u0, v0, u1, v1) in enumerate(regions):
        for j, T in enumerate((1, 4)):
            expected = sum(
                1
                for t in range(n - T)
                for c in range(3)
                if u0 <= flow[t, 1, c, 0] <= u1 and v0 <= flow[t, 1, c, 1] <= v1
            )
            assert _points_drawn(axes[i, j]) == expected


def test_flow_distribution_draws_every_finite_vector():
    flow = np.random.default_rng(2).normal(size=(40, 4, 5, 2))
    flow[0] = np.nan
    fig = F.flow_distribution_figure(flow, [(-1, -1, 1, 1)])
    assert _points_drawn(fig.axes[0]) == 39 * 20


def test_collision_figure_marks_every_bump_and_action_segment():
    t = np.arange(300) / 15.0
    action = np.repeat([1, 0, 3, 1, 2], 60)
    fig = F.collision_figure(
        t,
        np.linspace(0, 1, 300),
        [2.0, 9.5, 17.0],
        np.zeros(300),
        np.zeros(300),
        action,
        threshold=0.5,
    )
    ax_sig, _, ax_act = fig.axes[:3]
    red = [ln for ln in ax_sig.get_lines() if ln.get_color() == "#d62728"]
    assert len(red) == 3
    bars = [c for c in ax_act.collections if isinstance(c, PolyCollection)]
    assert len(bars) == 5


def test_frames_figure_draws_observed_and_predicted_arrows():
    images = [np.zeros((48, 64, 3), np.uint8)] * 2
    obs = np.ones((2, 4, 5, 2))
    obs[0, 0, 0] = np.nan
    fig = F.frames_with_flow_figure(images, obs, obs * 2, ["a", "b"])
    quivers = [c for ax in fig.axes for c in ax.collections if isinstance(c, Quiver)]
    assert [q.N for q in quivers] == [19, 19, 20, 20]


def test_sweep_and_curve_figures_plot_the_given_points(tmp_path):
    sweep = {
        "with_action": {
            "n_components": [300, 10, 50],
            "relative_reduction": [0.6, 0.2, 0.5],
            "log_likelihood_ratio": [2.0, 0.5, 1.5],
            "median_log_likelihood_ratio": [3.0, 0.4, 2.5],
        }
    }
    fig = F.reduction_vs_components_figure(sweep)
    line = fig.axes[0].get_lines()[0]
    np.testing.assert_allclose(line.get_xdata(), [10, 50, 300])  # sorted by size
    np.testing.assert_allclose(line.get_ydata(), [0.2, 0.5, 0.6])
    mean, median = F.likelihood_ratio_figure(sweep).axes[0].get_lines()[:2]
    np.testing.assert_allclose(mean.get_ydata(), [0.5, 1.5, 2.0])
    np.testing.assert_allclose(median.get_ydata(), [0.4, 2.5, 3.0])
    assert median.get_linestyle() == ":"
    png = F.save_figure(F.likelihood_ratio_figure(sweep), tmp_path / "f.png")
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert list(tmp_path.iterdir()) == [png]  # no temporary file left behind
    curve = F.learning_curve_figure(
        {"without_action": {"minutes": [1, 2], "relative_reduction": [0.1, 0.2]}}
    )
    np.testing.assert_allclose(curve.axes[0].get_lines()[0].get_ydata(), [0.1, 0.2])


def test_alignment_figure_shifts_the_command_by_the_delay():
    t = np.arange(100) / 15.0
    cmd = np.zeros(100)
    cmd[20:60] = 0.3
    fig = F.alignment_figure(
        t,
        np.zeros(100),
        cmd,
        6,
        np.arange(10),
        -(np.arange(10.0) ** 2),
        rate_hz=15.0,
        true_delay_frames=6,
    )
    shifted = fig.axes[2].get_lines()[1].get_ydata()  # the twin axis holds the commands
    assert np.isnan(shifted[:6]).all()
    np.testing.assert_allclose(shifted[6:], cmd[:-6])


def test_auto_arrow_scale_is_a_power_of_two_fitting_the_cell():
    flow = np.zeros((3, 4, 5, 2))
    flow[..., 0] = 2.0  # 2 px per frame everywhere
    scale = F.auto_arrow_scale(flow, cell_width=64.0)  # 0.45 * 64 / 2 = 14.4 -> 8
    assert scale == 8.0
    assert F.auto_arrow_scale(np.full((1, 1, 1, 2), np.nan), 64.0) == 1.0
