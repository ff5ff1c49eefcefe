"""``flowahead sweep``: bad input is one error line; a real `dask scheduler` + `dask worker`
pair (started here on 127.0.0.1) runs the cells through --scheduler; Ctrl-C keeps the
finished cells."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from flowahead.cli import main
from flowahead.evaluation.example_data import example_recording

FLOWAHEAD = [sys.executable, "-m", "flowahead"]
DASK = str(Path(sys.executable).with_name("dask"))
FAST_SETS = [
    "--set",
    "sweep_initial_std=none",
    "--set",
    "baselines=false",
    "--set",
    "curve_points=1",
    "--set",
    "max_delay_s=0.6",
]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--worlds", "0-x"], "--worlds: '0-x' is not valid"),
        (["--worlds", "0", "--set", "colour=red"], "unknown setting 'colour' for --set"),
        (["--worlds", "0", "--set", "grid=big"], "--set grid='big'"),
        (["--worlds", "0", "--set", "mode=fast"], "unknown mode 'fast'; choose from mean, map"),
        (["--worlds", "0", "--delays", "-1"], "actuation delay must be at least 0"),
        (["--worlds", "0", "--delays", "nan"], "actuation delay must be at least 0"),
        (["--worlds", "0", "--workers", "0"], "--workers must be at least 1, got 0"),
        (["--recordings", "/nonexistent/*.h5"], "no file matches"),
        ([], "a sweep needs --worlds or --recordings"),
    ],
)
def test_bad_input_is_one_error_line(args, message, tmp_path, capsys):
    assert main(["sweep", "--out", str(tmp_path / "s"), *args]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and message in err and "\n" not in err
    assert not (tmp_path / "s").exists()  # nothing is written before the input is checked


def test_an_out_that_is_a_file_is_refused(tmp_path, capsys):
    out = tmp_path / "s.h5"
    out.write_text("kept")
    assert main(["sweep", "--out", str(out), "--worlds", "0", "--collect"]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"error: --out {out} is a file; a sweep writes a folder"
    ]
    assert out.read_text() == "kept"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for_port(port: int, proc: subprocess.Popen, seconds: float = 60) -> None:
    deadline = time.time() + seconds
    while time.time() < deadline:
        assert proc.poll() is None, proc.stderr.read()
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise AssertionError(f"nothing listens on {port}")


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _sweep(files: Path, out: Path, sizes: str, *more: str) -> list[str]:
    """The command line of a fast sweep on the Recordings ``files`` (a glob), over ``sizes``."""
    return [*FLOWAHEAD, "sweep", "--recordings", str(files), *FAST_SETS, "--set", sizes,
            "--minutes", "2", "--test-minutes", "1", "--out", str(out), *more]  # fmt: skip


@pytest.fixture()
def recordings(tmp_path):
    d = tmp_path / "recs"
    d.mkdir()
    for s in (1, 2):
        example_recording(d / f"robot{s}.h5", n=600, seed=s)
    return d


def test_sweep_on_an_existing_cluster_through_scheduler(tmp_path, recordings):
    port = _free_port()
    env = {**os.environ, "FLOWAHEAD_NO_PROGRESS": "1", "DASK_SCHEDULER_ADDRESS": ""}
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.PIPE, "text": True}
    scheduler = subprocess.Popen(
        [DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
        env=env,
        **quiet,
    )
    worker = None
    try:
        _wait_for_port(port, scheduler)
        address = f"tcp://127.0.0.1:{port}"
        worker = subprocess.Popen(
            [DASK, "worker", address, "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard"],
            env=env,
            **quiet,
        )
        out = tmp_path / "sweep"
        # one Recording, two model sizes: the second cell reuses the first's data and delay
        cmd = _sweep(recordings / "robot1.h5", out, "size_scale=0.5,1", "--scheduler", address)
        proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
        assert proc.returncode == 0, proc.stderr[-3000:]
        assert "flowahead sweep" in proc.stdout and "report:" in proc.stdout
        table = pd.read_parquet(out / "results.parquet")
        assert len(table) == 2 and set(table["status"]) == {"ok"}
        assert set(table["world"]) == {"robot1"}
        assert sorted(set(table["size_scale"])) == ["0.5", "1.0"]
        summary = json.loads((out / "summary.json").read_text())
        assert [c["condition"] for c in summary["conditions"]] == [
            {"size_scale": "0.5"},
            {"size_scale": "1.0"},
        ]
        assert (out / "report.html").is_file()
    finally:
        for p in (worker, scheduler):
            if p is not None:
                _stop(p)


def _deliverable_sigint() -> None:
    """In the child before exec: SIGINT neither ignored nor blocked."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def test_ctrl_c_stops_the_sweep_and_keeps_finished_cells(tmp_path, recordings):
    out = tmp_path / "sweep"
    # cells that differ in the alignment each estimate their own delay (cells differing only
    # in the model share one and finish too fast to be interrupted)
    cmd = _sweep(recordings / "*.h5", out, "max_delay_s=0.6,0.65,0.7,0.75", "--workers", "1")
    env = {**os.environ, "FLOWAHEAD_NO_PROGRESS": "1", "DASK_SCHEDULER_ADDRESS": ""}
    # Ctrl-C as at a terminal: an ignored or blocked SIGINT (left by an earlier test or a
    # library thread in this process) is inherited across exec, and would stay so
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        preexec_fn=_deliverable_sigint,
    )
    cells = out / "cells"
    deadline = time.time() + 240
    while time.time() < deadline and proc.poll() is None:
        if cells.is_dir() and any(p.name[0] != "." for p in cells.iterdir()):
            break
        time.sleep(0.2)
    assert proc.poll() is None, proc.communicate()[1][-3000:]
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err[-3000:]
    assert "interrupted: finished cells are kept" in err
    done = [p for p in cells.iterdir() if p.name[0] != "."]
    assert 1 <= len(done) < 8
    assert all((p / "cell.json").is_file() for p in done)
    assert not (out / "results.parquet").exists()
