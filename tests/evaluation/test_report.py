"""report.html from saved results: embedded figures, existing links, the paper table."""

from __future__ import annotations

import html
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from browser import chromium, screenshot  # noqa: E402
from flowahead.errors import FlowaheadError
from flowahead.evaluation.report import (
    FIGURES,
    build_report,
    check_report,
    paper_comparison_rows,
)
from flowahead.evaluation.results import (
    FigureData,
    ModelRow,
    Prediction,
    ResultsError,
    example_result,
    load_run,
    save_run,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def synthetic_metrics(reduction: float = 0.55) -> dict:
    return example_result(reduction).metrics()


def synthetic_arrays(frames: bool = True) -> dict:
    rng = np.random.default_rng(1)
    n, rows, cols = 600, 4, 5
    action = np.repeat(rng.integers(0, 5, n // 30), 30).astype(np.int8)
    flow = rng.normal(0, 1, (n, rows, cols, 2)).astype(np.float32)
    t = np.arange(n) / 15.0
    cells = np.zeros((rows, cols), bool)
    cells[2:] = True
    arrays = {
        "flow_learn": flow,
        "action_learn": action,
        "velocity_learn": rng.normal(0.2, 0.05, (n, 2)),
        "bump_learn": rng.random(n) < 0.01,
        "region_cells": cells,
        "excerpt_time": t[:200],
        "excerpt_floor_v": flow[:200, 2:, :, 1].mean(axis=(1, 2)),
        "excerpt_command_v": (action[:200] == 1) * 0.3,
        "align_candidates": np.arange(10),
        "align_loglik": -((np.arange(10) - 6.0) ** 2),
        "time_test": t,
        "signal_credit": rng.random(n),
        "signal_looming": rng.random(n),
        "bump_test": rng.random(n) < 0.01,
        "flow_test": flow,
        "predicted_test": flow * 0.9,
        "action_test": action,
    }
    if frames:
        arrays |= {
            "frame_images": rng.integers(0, 255, (2, 60, 80, 3), dtype=np.uint8),
            "frame_observed": flow[:2],
            "frame_predicted": flow[1:3],
        }
    return arrays


def synthetic_run(run_dir: Path, *, frames: bool = True, topdown=()) -> None:
    sweep = tuple(
        ModelRow(f"size {k}", f"s{k}", flag, Prediction(1.0, 2.0, red, llr, llr, k), 1.0, std)
        for flag in (True, False)
        for k, red, llr, std in ((10, 0.2, 0.5, 1.0), (30, 0.4, 1.0, 0.5), (90, 0.5, 1.2, 0.25))
    )
    result = example_result(
        0.55, sweep=sweep, source="synthetic run", flow_aepe_vs_ground_truth=float("nan")
    )
    figures = FigureData(
        regions=((-0.5, -0.5, 0.5, 0.5), (0.5, 0.5, 1.5, 1.5)),
        conditional_horizons=(1, 2, 5),
        frame_titles=("a", "b"),
        topdown_images=tuple(topdown),
    )
    save_run(run_dir, result, figures, synthetic_arrays(frames))


def check_report_references(report: Path) -> None:
    assert check_report(report) == []


def test_report_embeds_every_figure_and_links_only_existing_files(tmp_path):
    synthetic_run(tmp_path)
    (tmp_path / "metrics.json").write_text("{}")
    report = build_report(tmp_path)
    check_report_references(report)
    # Every figure this run has data for is drawn, embedded and written beside the report.
    assert report.read_text().count("<img ") == len(FIGURES)  # odometry path drawn: no map
    for spec in FIGURES:
        assert (tmp_path / spec.filename).read_bytes()[:8] == PNG_MAGIC
    text = report.read_text()
    assert "The paper vs this run" in text and "synthetic run" in text
    assert "0.55" in text  # the run's own relative reduction is shown


def test_figures_lacking_data_are_left_out(tmp_path):
    synthetic_run(tmp_path, frames=False)
    (tmp_path / "metrics.json").write_text("{}")
    report = build_report(tmp_path)
    check_report_references(report)
    assert not (tmp_path / "fig7_frames.png").exists()
    assert report.read_text().count("<img ") == len(FIGURES) - 1


def test_nan_is_saved_as_null_and_round_trips(tmp_path):
    synthetic_run(tmp_path)
    result, figures, arrays = load_run(tmp_path)
    assert result.flow_aepe_vs_ground_truth is None  # NaN saved as null: "not available"
    assert result.source == "synthetic run" and figures.frame_titles == ("a", "b")
    assert arrays["flow_learn"].shape == (600, 4, 5, 2)


def test_a_torn_pair_of_results_files_is_refused(tmp_path):
    # a run that died between writing results.npz and results.json leaves a new .npz
    # beside the old .json: reading them together would mix two runs
    synthetic_run(tmp_path)
    old_json = (tmp_path / "results.json").read_bytes()
    synthetic_run(tmp_path)
    assert (
        "pair_token" not in load_run(tmp_path)[2]
    )  # a whole pair reads; the token is not an array
    (tmp_path / "results.json").write_bytes(old_json)
    with pytest.raises(ResultsError, match="written by different runs"):
        load_run(tmp_path)


def test_results_that_are_not_a_run_are_one_error(tmp_path):
    synthetic_run(tmp_path)
    npz = tmp_path / "results.npz"
    npz.write_bytes(npz.read_bytes()[:200])  # cut short: the zip's directory is gone
    with pytest.raises(ResultsError, match="results.npz: unreadable"):
        load_run(tmp_path)
    (tmp_path / "results.json").write_text('{"result": "x"}')
    with pytest.raises(ResultsError, match="not a flowahead results file"):
        load_run(tmp_path)


def test_paper_table_verdicts_follow_the_numbers():
    good = {row[0]: row[-1] for row in paper_comparison_rows(synthetic_metrics(0.55))}
    bad = {row[0]: row[-1] for row in paper_comparison_rows(synthetic_metrics(0.1))}
    assert good["Prediction error with action vs naive"] == "agrees"
    assert bad["Prediction error with action vs naive"] == "differs"
    assert bad["Action helps prediction"] == "differs"  # 0.1 with < 0.2 without
    assert good["Action-to-effect delay"] == "agrees"
    assert good["Reduction across model densities"] == "n/a"  # no size sweep given
    for row in paper_comparison_rows(synthetic_metrics(0.55)):
        assert ">=" in row[2] or ">" in row[2] or "<=" in row[2], row  # a stated rule


def test_paper_table_grades_partly_and_n_a_by_the_rule():
    from dataclasses import replace

    m = synthetic_metrics(0.35)  # between "partly" (0.3) and "agrees" (0.45)
    m["collision"] |= {"n_bumps": 3, "recall_at_1s": 0.33, "median_lead_s": 1.4}
    m["alignment"] |= {"estimated_delay_frames": 7, "true_delay_frames": 7.05, "ambiguous": True}
    rows = {row[0]: row[-1] for row in paper_comparison_rows(m)}
    assert rows["Prediction error with action vs naive"] == "partly"
    assert rows["Collisions anticipated"] == "differs"  # 1 of 3 is not "1-2 s ahead"
    assert rows["Action-to-effect delay"] == "partly"  # within a frame, but ambiguous
    m["collision"] |= {"recall_at_1s": 0.8}
    assert {r[0]: r[-1] for r in paper_comparison_rows(m)}["Collisions anticipated"] == "agrees"
    m["collision"] |= {"n_bumps": 0}
    assert {r[0]: r[-1] for r in paper_comparison_rows(m)}["Collisions anticipated"] == "n/a"
    part = example_result().with_action
    sizes = [
        ModelRow(f"size {v}", f"s{v}", True, replace(part, relative_reduction=v))
        for v in (0.5, 0.55, 0.6)
    ]
    rows = {row[0]: row[-1] for row in paper_comparison_rows(m, sizes)}
    assert rows["Reduction across model densities"] == "agrees"
    assert rows["Likelihood ratio vs naive"] == "agrees"  # 1.2 for the model and each size
    sizes.append(ModelRow("big", "big", True, replace(part, relative_reduction=0.1)))
    rows = {row[0]: row[-1] for row in paper_comparison_rows(m, sizes)}
    assert rows["Reduction across model densities"] == "differs"  # spread 0.5


def test_missing_results_is_one_clear_error(tmp_path):
    with pytest.raises(FlowaheadError, match="no results.json"):
        build_report(tmp_path)
    with pytest.raises(FlowaheadError, match="run folder not found"):
        build_report(tmp_path / "nope")


@pytest.mark.skipif(chromium() is None, reason="chromium not installed")
def test_report_renders_in_headless_chromium(tmp_path):
    synthetic_run(tmp_path)
    (tmp_path / "metrics.json").write_text("{}")
    screenshot(build_report(tmp_path), tmp_path / "shot.png")


def test_check_report_finds_broken_references(tmp_path):
    page = tmp_path / "report.html"
    page.write_text(
        '<img src="data:image/png;base64,aGVsbG8="><img src="gone.png">'
        '<a href="missing.json">m</a><a href="https://example.org">x</a>'
        '<a href="#fig1">ok</a>'
    )
    problems = check_report(page)
    assert problems == [
        "an embedded image is not a valid PNG",
        "image 'gone.png' not found",
        "link 'missing.json' is not a file beside the report",
        "link 'https://example.org' is not a file beside the report",
    ]


def test_simulator_maps_are_embedded_instead_of_the_odometry_path(tmp_path):
    from flowahead.evaluation import figures as F

    F.save_figure(F.path_figure(np.zeros((3, 2)), []), tmp_path / "topdown_learning.png")
    synthetic_run(
        tmp_path,
        topdown=[
            {"file": "topdown_learning.png", "heading": "Top-down map", "caption": "room"},
            {"file": "missing.png", "heading": "gone"},
        ],
    )
    (tmp_path / "metrics.json").write_text("{}")
    report = build_report(tmp_path)
    assert check_report(report) == []
    text = report.read_text()
    assert 'id="topdown_learning"' in text and "gone" not in text
    assert not (tmp_path / "fig9_path.png").exists()


def test_the_forecaster_is_named_for_what_it_is():
    from dataclasses import replace

    from flowahead.evaluation.report import model_label
    from flowahead.evaluation.settings import ModelSettings, RunSettings

    paper = RunSettings(model=ModelSettings.preset("paper"))
    assert model_label(example_result(settings=paper)) == (
        "IGMM, the paper's configuration (block, MAP, 90% mass)"
    )
    assert model_label(example_result()) == "IGMM, flowahead default (full covariance, GMR mean)"
    mixed = RunSettings(model=replace(ModelSettings(), covariance="block"))
    label = model_label(example_result(settings=mixed))
    assert "paper" not in label and "block covariance, GMR mean" in label
    assert label.endswith(
        "GMR mean combined with the linear regression, component regressions shrunk toward the "
        "linear one (30 pairs), Student t density, with the regressions' uncertainty, "
        "novelty 0.001"
    )
    own = RunSettings(model=replace(ModelSettings(), slope_prior=0.0))
    label = model_label(example_result(settings=own))
    assert "default" not in label and "shrunk" not in label


def _two_configuration_sweep():
    """Size-sweep rows of both configurations: the paper's reaches half only when large."""
    rows = []
    for config, points in (
        ("default", ((20, 0.70), (80, 0.72), (300, 0.71))),
        ("paper", ((25, -0.05), (120, 0.40), (1900, 0.70))),
    ):
        for k, red in points:
            for flag in (True, False):
                scores = Prediction(1.0, 2.0, red if flag else red / 4, 1.0, 1.0, k)
                rows.append(
                    ModelRow(f"{config} {k}", f"{config}{k}", flag, scores, 1.0, 1.0, config)
                )
    return tuple(rows)


def test_the_size_sweep_of_both_configurations_is_drawn_tabled_and_judged(tmp_path):
    from flowahead.evaluation.report import (
        PAPER_DENSITY_CLAIM,
        sweep_curves,
        sweep_rows_of,
        sweep_table_rows,
    )

    result = example_result(sweep=_two_configuration_sweep())
    curves = sweep_curves(result)
    assert set(curves) == {
        "with_action",
        "without_action",
        "paper_with_action",
        "paper_without_action",
    }
    # the main model (flowahead's default) is a point of the default lines only
    assert curves["with_action"]["n_components"] == [20, 80, 300, 80]
    assert curves["paper_with_action"]["n_components"] == [25, 120, 1900]
    assert len(sweep_table_rows(result)) == 12
    metrics = result.metrics()
    rows = {
        r[0]: r
        for r in paper_comparison_rows(
            metrics,
            sweep_rows_of(result, "default"),
            paper_sizes=sweep_rows_of(result, "paper"),
        )
    }
    assert rows["Reduction across model densities"][-1] == "agrees"  # 0.70 to 0.72
    assert rows[PAPER_DENSITY_CLAIM][-1] == "differs"  # -0.05 to 0.70
    assert "-0.05 to 0.7" in rows[PAPER_DENSITY_CLAIM][3]
    from flowahead.evaluation.report import run_comparison_rows  # what demo prints

    assert run_comparison_rows(result) == list(rows.values())
    # rows saved before the sweep learnt both configurations are flowahead's default
    old = example_result(sweep=tuple(replace_config(r, None) for r in result.sweep[:6]))
    assert len(sweep_rows_of(old, "default")) == 6 and not sweep_rows_of(old, "paper")
    # the report: the figure has both configurations, the table and the extra verdict row
    save_run(tmp_path, result, FigureData(), synthetic_arrays())
    (tmp_path / "metrics.json").write_text("{}")
    text = build_report(tmp_path).read_text()
    assert "Model-size sweep (held-out frames)" in text
    assert html.escape(PAPER_DENSITY_CLAIM) in text
    assert (tmp_path / "fig4_reduction_vs_components.png").read_bytes()[:8] == PNG_MAGIC


def replace_config(row, config):
    from dataclasses import replace

    return replace(row, configuration=config)
