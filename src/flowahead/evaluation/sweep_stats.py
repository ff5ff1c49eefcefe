"""Per-condition summaries of a sweep: means with 95% bootstrap CIs over worlds.

A *condition* is one combination of the swept values other than the world (the delay and
every ``--set``); its cells differ only in the world (or Recording), the unit that is
resampled. For a mean metric, each world contributes its value (the mean of its cells when
it has several) and the CI is the 2.5 and 97.5 percentiles of the means of ``n_boot``
resamples of the worlds with replacement. Recall and PR-AUC are pooled over the bumps of
the condition, ``sum(x_w * n_w) / sum(n_w)`` with ``n_w`` the bumps of world w, and the CI
resamples worlds for that ratio, so a world with many bumps weighs more and a world with
none adds nothing. Each metric also reports the per-world minimum and how many worlds (and,
pooled, bumps) it rests on.

The verdict on the action follows one rule, stated in summary.json: the action helps in a
condition when the 95% CI of the mean over worlds of (reduction with action - reduction
without action) lies above 0, hurts when it lies below, and is undecided otherwise or with
fewer than :data:`MIN_WORLDS` worlds (the percentile bootstrap of fewer is too coarse).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from flowahead.anticipation.anticipator import ANTICIPATOR_NAMES

BOOT_SEED = 20121004
MEAN_METRICS = (
    "reduction_with_action",
    "reduction_without_action",
    "action_gain",
    "llr_with_action",
    "llr_without_action",
    "delay_abs_error_frames",
    "delay_within_1_frame",
    "delay_paper_within_1_frame",
    "delay_uncertainty_frames",
    "delay_ambiguous",
    "delay_est_s",
    "coverage90_with_action",
    "mixture_beats_baselines",
    "llr_min_over_sizes",
    "coverage90_without_action",
    "false_alarms_per_min",
    "median_lead_s",
    "n_components_with_action",
    "n_components_without_action",
    "mass_share90_with_action",
    "mass_share90_without_action",
    "reduction_ridge_with_action",
    "reduction_ridge_without_action",
    "reduction_batch_gmm_with_action",
    "reduction_batch_gmm_without_action",
    "pipeline_wall_s",
)
POOLED_METRICS = ("recall_at_1s", "pr_auc_2s")
ANTICIPATORS = ANTICIPATOR_NAMES
MIN_WORLDS = 5
RULE = (
    "action helps in a condition when the 95% bootstrap CI (worlds resampled) of the mean "
    "of reduction_with_action - reduction_without_action lies above 0; hurts when it lies "
    f"below 0; undecided otherwise or with fewer than {MIN_WORLDS} worlds"
)


def _finite(values: Sequence[Any]) -> np.ndarray:
    v = np.array([np.nan if x is None else x for x in values], float)
    return v[np.isfinite(v)]


def bootstrap_mean(
    values: Sequence[float], *, n_boot: int = 2000, seed: int = BOOT_SEED
) -> dict[str, Any]:
    """Mean of ``values`` with the 95% percentile bootstrap CI; missing values dropped.

    >>> s = bootstrap_mean([1.0, 2.0, 3.0, None])
    >>> s["mean"], s["n"], s["min"], 1.0 <= s["ci95"][0] <= s["ci95"][1] <= 3.0
    (2.0, 3, 1.0, True)
    """
    v = _finite(values)
    if len(v) == 0:
        return {"mean": None, "ci95": None, "min": None, "n": 0}
    ci = None
    if len(v) >= 2:
        rng = np.random.default_rng(seed)
        means = v[rng.integers(0, len(v), size=(n_boot, len(v)))].mean(axis=1)
        ci = [float(x) for x in np.percentile(means, [2.5, 97.5])]
    return {"mean": float(v.mean()), "ci95": ci, "min": float(v.min()), "n": int(len(v))}


def bootstrap_ratio(
    values: Sequence[float], weights: Sequence[float], *, n_boot: int = 2000, seed: int = BOOT_SEED
) -> dict[str, Any]:
    """The pooled ``sum(x * n) / sum(n)`` over worlds with its 95% bootstrap CI.

    ``values[w]``: a world's rate (recall, PR-AUC) or None; ``weights[w]``: its events (bumps).
    Worlds without events or without a value add nothing.

    >>> s = bootstrap_ratio([1.0, 0.0, None], [3, 1, 0])
    >>> s["pooled"], s["events"], s["n"], s["min"]
    (0.75, 4, 2, 0.0)
    """
    x = np.array([np.nan if a is None else a for a in values], float)
    n = np.array([0 if b is None else b for b in weights], float)
    keep = np.isfinite(x) & (n > 0)
    x, n = x[keep], n[keep]
    if len(x) == 0:
        return {"pooled": None, "ci95": None, "min": None, "n": 0, "events": 0}
    hits = x * n
    ci = None
    if len(x) >= 2:
        rng = np.random.default_rng(seed)
        idx = rng.integers(0, len(x), size=(n_boot, len(x)))
        ratios = hits[idx].sum(axis=1) / n[idx].sum(axis=1)
        ci = [float(r) for r in np.percentile(ratios, [2.5, 97.5])]
    return {
        "pooled": float(hits.sum() / n.sum()),
        "ci95": ci,
        "min": float(x.min()),
        "n": int(len(x)),
        "events": int(n.sum()),
    }


def _verdict(gain: dict[str, Any]) -> str:
    ci = gain.get("ci95")
    if gain.get("n", 0) < MIN_WORLDS or ci is None:
        return "undecided"
    if ci[0] > 0:
        return "helps"
    if ci[1] < 0:
        return "hurts"
    return "undecided"


def per_world(table, columns: Sequence[str]):
    """One row per world (means of its cells) with the columns that exist."""
    cols = [c for c in columns if c in table.columns]
    return table.groupby("world", sort=False)[cols].mean(numeric_only=True)


def condition_summary(table, *, n_boot: int = 2000) -> dict[str, Any]:
    """The metrics of the cells of one condition (all finished): means and pooled rates."""
    import pandas as pd

    t = table.copy()
    pooled_cols = [*POOLED_METRICS, *(f"{a}_{m}" for a in ANTICIPATORS for m in POOLED_METRICS)]
    numeric = [*MEAN_METRICS, *pooled_cols]
    for c in [*numeric, "n_bumps", "delay_error_frames"]:
        if c in t.columns:
            t[c] = pd.to_numeric(t[c], errors="coerce").astype(float)
    if {"reduction_with_action", "reduction_without_action"} <= set(t.columns):
        t["action_gain"] = t["reduction_with_action"] - t["reduction_without_action"]
    if "delay_error_frames" in t.columns:
        t["delay_abs_error_frames"] = t["delay_error_frames"].abs()
    worlds = per_world(t, numeric)
    out: dict[str, Any] = {"n_worlds": int(t["world"].nunique()), "metrics": {}}
    for m in MEAN_METRICS:
        if m in worlds.columns:
            out["metrics"][m] = bootstrap_mean(worlds[m].tolist(), n_boot=n_boot)
    # pooled: hits and bumps summed within a world first, then the ratio over worlds
    t["_bumps"] = t["n_bumps"].fillna(0) if "n_bumps" in t.columns else 0.0
    for m in pooled_cols:
        if m not in t.columns:
            continue
        hits = (t[m] * t["_bumps"]).where(t[m].notna())
        g = (
            t.assign(_hits=hits, _n=t["_bumps"].where(t[m].notna(), 0.0))
            .groupby("world", sort=False)[["_hits", "_n"]]
            .sum(min_count=1)
        )
        rate = (g["_hits"] / g["_n"].where(g["_n"] > 0)).tolist()
        out["metrics"][m] = bootstrap_ratio(rate, g["_n"].fillna(0).tolist(), n_boot=n_boot)
    out["n_bumps"] = int(t["_bumps"].sum())
    gain = out["metrics"].get("action_gain", {})
    out["action_verdict"] = _verdict(gain)
    return out


def summarise(table, swept: Sequence[str], *, n_boot: int = 2000) -> dict[str, Any]:
    """summary.json: for each condition (combination of ``swept`` values), its summary."""
    ok = table[table["status"] == "ok"] if len(table) else table
    conds = [c for c in swept if c in table.columns]
    out: dict[str, Any] = {
        "rule": RULE,
        "bootstrap": {"n_boot": n_boot, "seed": BOOT_SEED, "resampled": "worlds", "level": 0.95},
        "pooling": "recall_at_1s and pr_auc_2s: sum(x * n_bumps) / sum(n_bumps) over the "
        "condition's worlds",
        "condition_columns": conds,
        "conditions": [],
    }
    if not len(table):
        return out
    groups = table.groupby(conds, dropna=False, sort=False) if conds else [((), table)]
    for values, part in groups:
        values = values if isinstance(values, tuple) else (values,)
        condition = {c: _plain(v) for c, v in zip(conds, values, strict=True)}
        done = part[part["status"] == "ok"]
        entry: dict[str, Any] = {
            "condition": condition,
            "n_cells": int(len(part)),
            "n_failed": int((part["status"] != "ok").sum()),
        }
        if len(done):
            entry |= condition_summary(done, n_boot=n_boot)
        out["conditions"].append(entry)
    out["n_ok"] = int(len(ok))
    return out


def _plain(value: Any) -> Any:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return None
    return value.item() if isinstance(value, np.generic) else value
