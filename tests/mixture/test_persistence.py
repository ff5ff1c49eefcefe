"""save/load: an exact round trip, and one clear ValueError for corrupt or foreign files."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from flowahead.errors import DataError, InvalidParameterError
from flowahead.mixture import IncrementalGMM


def _trained(covariance="full", dtype=np.float64):
    rng = np.random.default_rng(30)
    blocks = 2 if covariance == "block" else None
    model = IncrementalGMM(
        5,
        initial_std=[1, 2, 1, 1, 0.5],
        covariance=covariance,
        blocks=blocks,
        v_min=50,
        sp_min=2,
        max_components=8,
        dtype=dtype,
    )
    return model.partial_fit(rng.normal(size=(300, 5)) * 3)


@pytest.mark.parametrize(
    ("covariance", "dtype"), [("full", np.float64), ("block", np.float64), ("full", np.float32)]
)
def test_round_trip_is_exact_and_learning_continues_identically(tmp_path, covariance, dtype):
    model = _trained(covariance, dtype)
    path = tmp_path / "model.npz"
    model.save(path)
    loaded = IncrementalGMM.load(path)
    assert loaded.options() == model.options()
    for name in (
        "weights_",
        "means_",
        "covariances_",
        "precisions_",
        "log_determinants_",
        "ages_",
        "sp_",
        "component_ids_",
        "last_posterior_",
    ):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(model, name))
    more = np.random.default_rng(31).normal(size=(100, 5)) * 3
    model.partial_fit(more)
    loaded.partial_fit(more)
    np.testing.assert_array_equal(loaded.precisions_, model.precisions_)
    np.testing.assert_array_equal(loaded.component_ids_, model.component_ids_)
    assert loaded.n_samples_seen_ == model.n_samples_seen_ == 400


def test_save_replaces_atomically_and_leaves_no_temporary_files(tmp_path):
    path = tmp_path / "m.npz"
    path.write_bytes(b"old")
    _trained().save(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npz"]
    with pytest.raises(InvalidParameterError, match="it is a folder; give a file name"):
        _trained().save(tmp_path)  # the target is a folder: refused before anything is written
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npz"]


def _rewrite(src, dst, change):
    with np.load(src) as data:
        arrays = {k: data[k] for k in data.files}
    change(arrays)
    with open(dst, "wb") as handle:
        np.savez(handle, **arrays)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda a: a.pop("format"), "marker"),
        (lambda a: a.update(format_version=np.array(99)), "version 99"),
        (lambda a: a.update(mean=a["mean"][:, :3]), "'mean'"),
        (lambda a: a.pop("prec_0"), "'prec_0'"),
        (lambda a: a.update(cov_0=np.full_like(a["cov_0"], np.nan)), "NaN"),
        (lambda a: a.update(options=np.array(json.dumps({"dim": 5}))), "options"),
        (lambda a: a.update(options=np.array("{not json")), "options"),
    ],
)
def test_damaged_files_are_refused_naming_the_problem(tmp_path, change, message):
    good = tmp_path / "good.npz"
    _trained().save(good)
    bad = tmp_path / "bad.npz"
    _rewrite(good, bad, change)
    with pytest.raises(ValueError, match=message):
        IncrementalGMM.load(bad)


@pytest.mark.parametrize("content", [b"", b"not a model at all", b"PK\x03\x04broken zip"])
def test_corrupt_or_foreign_bytes_are_refused(tmp_path, content):
    path = tmp_path / "x.npz"
    path.write_bytes(content)
    with pytest.raises(ValueError, match="not an IncrementalGMM file"):
        IncrementalGMM.load(path)


def test_truncated_file_is_refused(tmp_path):
    path = tmp_path / "m.npz"
    _trained().save(path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises((ValueError, zipfile.BadZipFile)):
        IncrementalGMM.load(path)


def test_missing_file_is_reported():
    with pytest.raises(FileNotFoundError, match="not found"):
        IncrementalGMM.load("/nonexistent/model.npz")


def test_state_arrays_round_trip_in_memory_and_are_the_file(tmp_path):
    model = _trained("block")
    state = model.state_arrays()
    model.save(tmp_path / "m.npz")
    with np.load(tmp_path / "m.npz") as data:
        assert sorted(data.files) == sorted(state)
        for name in data.files:
            np.testing.assert_array_equal(data[name], state[name])
            assert data[name].dtype == state[name].dtype
    rebuilt = IncrementalGMM.from_state_arrays(state)
    assert rebuilt.options() == model.options()
    more = np.random.default_rng(32).normal(size=(50, 5)) * 3
    model.partial_fit(more)
    rebuilt.partial_fit(more)
    np.testing.assert_array_equal(rebuilt.precisions_, model.precisions_)
    np.testing.assert_array_equal(rebuilt.last_posterior_, model.last_posterior_)


def test_state_arrays_are_copies():
    model = _trained()
    state = model.state_arrays()
    before = {name: value.copy() for name, value in state.items()}
    model.partial_fit(np.random.default_rng(33).normal(size=(20, 5)) * 3)
    for name, value in state.items():
        np.testing.assert_array_equal(value, before[name])
    rebuilt = IncrementalGMM.from_state_arrays(state)
    state["mean"][:] = 0.0  # the rebuilt model does not share the caller's arrays
    np.testing.assert_array_equal(rebuilt.means_, before["mean"])


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda a: a.pop("sp"), "missing array 'sp'"),
        (lambda a: a.update(ids=a["ids"].astype(np.float64)), "array 'ids'"),
        (lambda a: a.update(counters=np.zeros(2, np.int64)), "array 'counters'"),
        (lambda a: a.update(options=np.array("[1, 2]")), "invalid model options"),
    ],
)
def test_damaged_state_arrays_are_data_errors_naming_the_array(change, message):
    state = _trained().state_arrays()
    change(state)
    with pytest.raises(DataError, match=message):
        IncrementalGMM.from_state_arrays(state)
    with pytest.raises(DataError, match=f"^model.npz: {message}"):
        IncrementalGMM.from_state_arrays(state, source="model.npz")


def test_a_single_npy_array_is_refused(tmp_path):
    path = tmp_path / "x.npz"
    with open(path, "wb") as handle:
        np.save(handle, np.zeros(3))
    with pytest.raises(DataError, match="not an IncrementalGMM file"):
        IncrementalGMM.load(path)
