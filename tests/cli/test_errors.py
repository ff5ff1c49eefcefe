"""How the command line reports errors: user errors as one line (2), bugs with a traceback (1)."""

from __future__ import annotations

import pytest

import flowahead.evaluation.flow_extraction as flow_extraction
from flowahead import __version__
from flowahead.cli import main
from flowahead.errors import DataError, FlowaheadError, InvalidParameterError


def _recording_path(tmp_path):
    path = tmp_path / "run.h5"
    path.write_bytes(b"")  # never read: the library function is replaced
    return path


def test_internal_bug_prints_traceback_and_bug_line(tmp_path, capsys, monkeypatch):
    def broken(*args, **kwargs):
        return 1 / 0

    monkeypatch.setattr(flow_extraction, "extract_flow", broken)
    assert main(["flow", str(_recording_path(tmp_path))]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[0] == "Traceback (most recent call last):"
    assert "ZeroDivisionError: division by zero" in err
    assert "bug in flowahead" in err[-1] and __version__ in err[-1]
    assert not any(line.startswith("error:") for line in err)


@pytest.mark.parametrize("exc", [ValueError("bad"), KeyError("k"), FileNotFoundError("x")])
def test_plain_library_exceptions_are_bugs_not_user_errors(tmp_path, capsys, monkeypatch, exc):
    def broken(*args, **kwargs):
        raise exc

    monkeypatch.setattr(flow_extraction, "extract_flow", broken)
    assert main(["flow", str(_recording_path(tmp_path))]) == 1
    err = capsys.readouterr().err
    assert "Traceback" in err and "bug in flowahead" in err


@pytest.mark.parametrize(
    "exc",
    [
        FlowaheadError("it broke\nsecond line"),
        DataError("it broke"),
        InvalidParameterError("it broke"),
    ],
)
def test_flowahead_errors_are_one_line(tmp_path, capsys, monkeypatch, exc):
    def refuse(*args, **kwargs):
        raise exc

    monkeypatch.setattr(flow_extraction, "extract_flow", refuse)
    assert main(["flow", str(_recording_path(tmp_path))]) == 2
    assert capsys.readouterr().err.strip().splitlines() == ["error: it broke"]


def test_bad_option_is_one_error_line(tmp_path, capsys):
    assert main(["flow", str(_recording_path(tmp_path)), "--grid", "five-by-four"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: grid must be COLSxROWS")


def test_interrupt_exits_130(tmp_path, capsys, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(flow_extraction, "extract_flow", interrupted)
    assert main(["flow", str(_recording_path(tmp_path))]) == 130
    assert "Traceback" not in capsys.readouterr().err
