"""Image and depth compression of Recordings: size, write and read speed, portability.

Simulates a short run at 320x240 (RGB and depth, as the simulator writes them), then writes
the same frames chunk by chunk (one frame a chunk, as RecordingWriter does) with each codec
and reads them back. Prints JSON: MB, write and read ms per frame (RGB + depth) and whether
plain h5py, without importing hdf5plugin, can read the file. Run
``python benchmarks/bench_compression.py [--quick] [--seconds S]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("FLOWAHEAD_NO_PROGRESS", "1")

import h5py  # noqa: E402
import hdf5plugin  # noqa: E402
import numpy as np  # noqa: E402

from flowahead.io import Recording  # noqa: E402
from flowahead.sim import SimConfig, simulate  # noqa: E402

CODECS = {
    "blosc-lz4": lambda: dict(
        hdf5plugin.Blosc(cname="lz4", clevel=5, shuffle=hdf5plugin.Blosc.SHUFFLE)
    ),
    "gzip-1": lambda: {"compression": "gzip", "compression_opts": 1, "shuffle": True},
    "gzip-4": lambda: {"compression": "gzip", "compression_opts": 4, "shuffle": True},
    "lzf": lambda: {"compression": "lzf", "shuffle": True},
    "none": lambda: {},
}

PLAIN_READ = (
    "import sys, h5py; f = h5py.File(sys.argv[1], 'r'); f['image'][0]; f['depth'][0]; print('ok')"
)


def measure(name: str, images: np.ndarray, depth: np.ndarray, folder: Path) -> dict:
    path = folder / f"{name}.h5"
    n = images.shape[0]
    start = time.perf_counter()
    with h5py.File(path, "w") as h5:
        for key, data in (("image", images), ("depth", depth)):
            ds = h5.create_dataset(
                key,
                shape=(0, *data.shape[1:]),
                maxshape=(None, *data.shape[1:]),
                dtype=data.dtype,
                chunks=(1, *data.shape[1:]),
                **CODECS[name](),
            )
            for i in range(n):
                ds.resize(i + 1, axis=0)
                ds[i] = data[i]
    write = time.perf_counter() - start
    start = time.perf_counter()
    with h5py.File(path, "r") as h5:
        for i in range(n):
            h5["image"][i]
            h5["depth"][i]
    read = time.perf_counter() - start
    plain = subprocess.run(
        [sys.executable, "-c", PLAIN_READ, str(path)], capture_output=True, text=True
    )
    return {
        "codec": name,
        "mb": round(path.stat().st_size / 1e6, 2),
        "write_ms_per_frame": round(1000 * write / n, 3),
        "read_ms_per_frame": round(1000 * read / n, 3),
        "plain_h5py_reads": plain.returncode == 0,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="10 simulated seconds")
    parser.add_argument("--seconds", type=float, default=40.0, help="simulated seconds")
    args = parser.parse_args()
    seconds = 10.0 if args.quick else args.seconds
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        src = simulate(SimConfig(world_seed=1), seconds / 60.0, folder / "run.h5")
        rec = Recording.load(src, images=True, depth=True)
        rows = [measure(name, rec.image, rec.depth, folder) for name in CODECS]
    print(json.dumps({"frames": int(rec.n_frames), "size": "320x240", "codecs": rows}, indent=1))


if __name__ == "__main__":
    main()
