"""``flowahead --help`` and ``flowahead VERB --help`` import none of the heavy libraries.

Command modules import the library inside their command functions, so asking for help
stays fast. The check is behavioural (which modules got imported), not a timing; the
times are measured by benchmarks/bench_startup.py.
"""

from __future__ import annotations

import json
import subprocess
import sys

HEAVY = (
    "cv2",
    "h5py",
    "hdf5plugin",
    "rosbags",
    "mujoco",
    "numba",
    "scipy",
    "sklearn",
    "matplotlib",
    "dask",
    "distributed",
    "pandas",
    "pyarrow",
    "rerun",
)

# Runs in a fresh interpreter: --help of the root, then of every verb, noting after each
# which heavy modules have been imported so far (the first verb to import one is named).
_PROBE = """
import contextlib, io, json, sys
import typer
from flowahead.cli import app, main

heavy = json.loads(sys.argv[1])
group = typer.main.get_command(app)
verbs = sorted(group.list_commands(None))
seen, codes = {}, {}
for verb in [None, *verbs]:
    argv = ["--help"] if verb is None else [verb, "--help"]
    with contextlib.redirect_stdout(io.StringIO()):
        codes[verb or "(root)"] = main(argv)
    seen[verb or "(root)"] = sorted(m for m in heavy if m in sys.modules)
print(json.dumps({"verbs": verbs, "codes": codes, "seen": seen}))
"""


def _probe() -> dict:
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE, json.dumps(HEAVY)],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_help_imports_no_heavy_module():
    result = _probe()
    assert {"flow", "simulate", "import-bag", "bench", "demo"} <= set(result["verbs"])
    assert all(code == 0 for code in result["codes"].values()), result["codes"]
    imported = {name: mods for name, mods in result["seen"].items() if mods}
    assert not imported, f"--help imported heavy modules (cumulative, by verb): {imported}"


def test_python_m_flowahead_help_imports_no_heavy_module():
    code = (
        "import runpy, sys, json\n"
        "sys.argv = ['flowahead', '--help']\n"
        "try:\n"
        "    runpy.run_module('flowahead', run_name='__main__')\n"
        "except SystemExit:\n"
        "    pass\n"
        f"print(json.dumps([m for m in {list(HEAVY)!r} if m in sys.modules]), file=sys.stderr)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert "Usage" in proc.stdout
    assert json.loads(proc.stderr.strip().splitlines()[-1]) == []
