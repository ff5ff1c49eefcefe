"""End to end: `flowahead demo --quick` (CI), the cached re-run, `flowahead report`."""

from __future__ import annotations

import json

import pytest

from flowahead.cli import main
from flowahead.evaluation.metrics_json import CONTRACT, PREDICTION_KEYS, read_metrics
from flowahead.evaluation.report import check_report


def _check_run(out):
    metrics = read_metrics(out / "metrics.json")  # validates the DESIGN.md contract
    for section, keys in CONTRACT.items():
        assert set(keys) <= set(metrics[section]), section
    for part in ("with_action", "without_action"):
        assert set(PREDICTION_KEYS) <= set(metrics["prediction"][part])
    align = metrics["alignment"]
    assert abs(align["estimated_delay_frames"] - align["true_delay_frames"]) <= 1
    assert metrics["prediction"]["with_action"]["relative_reduction"] > 0
    assert metrics["prediction"]["horizon_frames"] >= 1
    assert metrics["collision"]["n_bumps"] > 0
    assert 0 <= metrics["flow"]["aepe_vs_ground_truth"] < 2.0
    assert metrics["timing"]["flow_ms_per_frame"] > 0
    pred = metrics["prediction"]
    refs = ("naive", "ridge", "batch_gmm", "paper")
    keys = ["naive"] + [
        f"{r}_{side}" for r in refs[1:] for side in ("with_action", "without_action")
    ]
    for key in keys:
        assert {"aepe", "relative_reduction", "log_likelihood_ratio"} <= set(pred["baselines"][key])
    assert set(pred["paper_configuration"]) == {"with_action", "without_action"}
    assert 0.0 <= pred["with_action"]["interval_coverage_90"] <= 1.0
    assert align["uncertainty_frames"] >= 0 and isinstance(align["ambiguous"], bool)
    ci = metrics["collision"]["recall_at_1s_ci"]
    if metrics["collision"]["n_bumps"] >= 2:
        lo, hi = ci
        assert 0.0 <= lo <= metrics["collision"]["recall_at_1s"] <= hi <= 1.0
    else:  # one held-out bump: no interval (the contract's null)
        assert ci is None
    assert metrics["run"]["simulated"] and metrics["run"]["actuation_delay_s"] == 0.4
    report = out / "report.html"
    assert check_report(report) == []
    assert report.read_text().count("<img ") >= 8
    return metrics


def test_quick_demo_end_to_end(tmp_path, capsys):
    out = tmp_path / "run"
    # One learning minute (--quick's are 2) and a half-minute guard section (--quick's is 1
    # minute): the same code, less driving.
    quick = ["demo", "--quick", "--minutes", "1", "--guard-minutes", "0.5", "--out", str(out)]
    assert main(quick) == 0
    printed = capsys.readouterr().out
    assert "the paper vs this run" in printed and "report:" in printed
    first = _check_run(out)
    assert (first["run"]["minutes"], first["run"]["test_minutes"]) == (1.0, 1.0)
    # The guard section: the run's own world and horizon driven without and with the guard
    guard = json.loads((out / "guard.json").read_text())
    runs = [(r["world_seed"], r["guard"], r["minutes"], r["frames"]) for r in guard["runs"]]
    assert runs == [(0, False, 0.5, 450), (0, True, 0.5, 450)]
    assert guard["settings"]["horizon"] == first["prediction"]["horizon_frames"]
    assert guard["settings"]["actuation_delay_s"] == 0.4
    assert guard["summary"]["no_guard"]["stops"] == 0
    assert (out / "fig10_guard.png").is_file()
    html = (out / "report.html").read_text()
    assert "Anticipation in the loop: the guard" in html
    assert "at most 2 false alarms per minute" in html and "1.5 s to contact" in html
    # Same arguments: every stage comes from the cache and the numbers are the same.
    assert main(quick) == 0
    stages = json.loads((out / "results.json").read_text())["result"]["stages"]
    assert stages and all(s["reused"] for s in stages)
    assert read_metrics(out / "metrics.json")["prediction"] == first["prediction"]
    # The report can be rebuilt from the saved results alone.
    (out / "report.html").unlink()
    (out / "fig6_collision.png").unlink()
    assert main(["report", str(out)]) == 0
    assert (out / "fig6_collision.png").is_file()
    assert check_report(out / "report.html") == []


@pytest.mark.slow
def test_default_demo_end_to_end(tmp_path):
    out = tmp_path / "run"
    assert main(["demo", "--out", str(out)]) == 0
    metrics = _check_run(out)
    assert (
        metrics["prediction"]["with_action"]["relative_reduction"]
        > (metrics["prediction"]["without_action"]["relative_reduction"])
    )


def test_demo_help_and_bad_input(tmp_path, capsys):
    assert main(["demo", "--help"]) == 0
    assert main(["report", "--help"]) == 0
    capsys.readouterr()
    assert main(["demo", "--recording", str(tmp_path / "none.h5"), "--out", str(tmp_path)]) == 2
    assert capsys.readouterr().err.strip() == f"error: recording not found: {tmp_path / 'none.h5'}"
    assert main(["report", str(tmp_path)]) == 2
    assert "no results.json" in capsys.readouterr().err
