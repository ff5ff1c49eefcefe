"""metrics.json: the run's machine-readable figures, in the contract of docs/architecture.md.

Contract (keys may be added, never renamed)::

    {"alignment":  {"estimated_delay_frames", "true_delay_frames", "curve"},
     "prediction": {"horizon_frames", "with_action": {...}, "without_action": {...}},
     "collision":  {"n_bumps", "recall_at_1s", "median_lead_s", "false_alarms_per_min",
                    "pr_auc_2s"},
     "flow":       {"method", "aepe_vs_ground_truth"},
     "timing":     {"flow_ms_per_frame", "learn_predict_ms_per_step"}}

with ``with_action``/``without_action`` holding aepe, aepe_naive, relative_reduction,
log_likelihood_ratio and n_components. A section may be left out when that part was not
run (``flowahead evaluate`` writes prediction, alignment and collision; the demo writes
all five); a section that is present must hold all its keys. Values are numbers, null
(unknown, e.g. the true delay of a real robot run, or NaN) or, for ``curve`` and
``method``, a list / string. The file is written atomically.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from flowahead.errors import FlowaheadError, InputNotFoundError
from flowahead.files import atomic_path, to_jsonable

PREDICTION_KEYS = (
    "aepe",
    "aepe_naive",
    "relative_reduction",
    "log_likelihood_ratio",
    "n_components",
)
CONTRACT: dict[str, tuple[str, ...]] = {
    "alignment": ("estimated_delay_frames", "true_delay_frames", "curve"),
    "prediction": ("horizon_frames", "with_action", "without_action"),
    "collision": ("n_bumps", "recall_at_1s", "median_lead_s", "false_alarms_per_min", "pr_auc_2s"),
    "flow": ("method", "aepe_vs_ground_truth"),
    "timing": ("flow_ms_per_frame", "learn_predict_ms_per_step"),
}
_NESTED = {("prediction", "with_action"), ("prediction", "without_action")}


class MetricsError(FlowaheadError, ValueError):
    """A metrics mapping does not follow the metrics.json contract."""


def _check_number(where: str, value: Any) -> None:
    if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))):
        raise MetricsError(f"metrics: '{where}' must be a number or null, got {value!r}")


def validate_metrics(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """Check a metrics mapping against the contract; return its JSON-ready form.

    Raises
    ------
    MetricsError
        Naming the first missing key or wrongly typed value.
    """
    data = to_jsonable(metrics)
    present = [k for k in CONTRACT if k in data]
    if not present:
        raise MetricsError(f"metrics: no known section (expected some of {list(CONTRACT)})")
    for section in present:
        body = data[section]
        if not isinstance(body, dict):
            raise MetricsError(f"metrics: section '{section}' must be an object")
        for key in CONTRACT[section]:
            where = f"{section}.{key}"
            if key not in body:
                raise MetricsError(f"metrics: missing key '{where}'")
            value = body[key]
            if (section, key) in _NESTED:
                if not isinstance(value, dict):
                    raise MetricsError(f"metrics: '{where}' must be an object")
                for sub in PREDICTION_KEYS:
                    if sub not in value:
                        raise MetricsError(f"metrics: missing key '{where}.{sub}'")
                    _check_number(f"{where}.{sub}", value[sub])
            elif (section, key) == ("alignment", "curve"):
                if not isinstance(value, list):
                    raise MetricsError(f"metrics: '{where}' must be a list")
            elif (section, key) == ("flow", "method"):
                if value is not None and not isinstance(value, str):
                    raise MetricsError(f"metrics: '{where}' must be a string")
            else:
                _check_number(where, value)
    return data


def write_metrics(path: str | os.PathLike[str], metrics: Mapping[str, Any]) -> Path:
    """Validate ``metrics`` and write it as indented JSON, atomically.

    Returns
    -------
    Path
        The written file.
    """
    data = validate_metrics(metrics)
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n")
    return path


def read_metrics(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and validate a metrics.json."""
    path = Path(path)
    if not path.exists():
        raise InputNotFoundError(f"metrics file not found: {path}")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise MetricsError(f"{path}: not JSON ({exc.msg} at line {exc.lineno})") from None
    return validate_metrics(data)
