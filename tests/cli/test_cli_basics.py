"""The command line: --version, --help, one-line errors."""

from __future__ import annotations

import subprocess
import sys

import pytest

from flowahead import __version__
from flowahead.cli import main


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"flowahead {__version__}"


def test_help_lists_command(capsys):
    assert main(["--help"]) == 0
    assert "flowahead" in capsys.readouterr().out


def test_unknown_option_is_one_clear_line():
    proc = subprocess.run(
        [sys.executable, "-m", "flowahead", "--no-such-option"], capture_output=True, text=True
    )
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.splitlines() == [
        "error: No such option: --no-such-option (see flowahead --help)"
    ]


@pytest.mark.parametrize(
    "argv, line",
    [
        (["simulate", "--zzz"], "error: No such option: --zzz (see flowahead simulate --help)"),
        (["simulate"], "error: Missing option '--out' (see flowahead simulate --help)"),
        (["nosuchverb"], "error: No such command 'nosuchverb' (see flowahead --help)"),
    ],
)
def test_a_refused_command_line_is_one_error_line(argv, line, capsys):
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert captured.err.splitlines() == [line] and captured.out == ""


def test_a_value_of_the_wrong_type_names_the_option(capsys):
    assert main(["simulate", "--out", "x.h5", "--minutes", "abc"]) == 2
    (line,) = capsys.readouterr().err.splitlines()
    assert line.startswith("error: Invalid value for '--minutes'")
    assert line.endswith("(see flowahead simulate --help)")


def test_no_verb_shows_the_help(capsys):
    assert main([]) == 2
    assert "Usage: flowahead [OPTIONS] COMMAND" in capsys.readouterr().err
