"""Screenshot of the Rerun viewer on the last seconds of a live .rrd (for docs/live_viewer.png).

The native viewer opens a recording at its start; this cuts the recording to its last
``--last-s`` seconds (static entities kept), adds the live layout, and lets the viewer
render it headless (Xvfb, Mesa's software Vulkan) and save a PNG. Needs the Debian
packages xvfb, xauth and mesa-vulkan-drivers. Run
``python docs/viewer_screenshot.py run.rrd docs/live_viewer.png [--last-s 30]``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import pyarrow.compute as pc
from rerun.chunk import Chunk, ChunkStore, RrdReader

from flowahead.live.viz import blueprint

APPLICATION = "flowahead-live"


def _seconds(batch):
    return pc.divide(pc.cast(pc.cast(batch.column("time"), "int64"), "float64"), 1e9)


def excerpt(rrd: Path, out: Path, last_s: float) -> None:
    """The static chunks and the rows of the last ``last_s`` seconds of ``rrd``."""
    chunks = RrdReader(rrd).stream().to_chunks()
    end = max(
        max(_seconds(c.to_record_batch()).to_pylist())
        for c in chunks
        if "time" in c.timeline_names and not c.is_static
    )
    keep = []
    for chunk in chunks:
        if chunk.is_static or "time" not in chunk.timeline_names:
            keep.append(chunk)
            continue
        batch = chunk.to_record_batch()
        rows = batch.filter(pc.greater_equal(_seconds(batch), end - last_s))
        if rows.num_rows:
            keep.extend(Chunk.from_record_batch(rows, entity_path=chunk.entity_path))
    ChunkStore.from_chunks(keep).write_rrd(out, application_id=APPLICATION, recording_id="shot")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rrd", type=Path)
    parser.add_argument("png", type=Path)
    parser.add_argument("--last-s", type=float, default=30.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        cut, layout = Path(tmp) / "cut.rrd", Path(tmp) / "layout.rbl"
        excerpt(args.rrd, cut, args.last_s)
        blueprint(("credit", "td", "looming"), with_map=True).save(APPLICATION, layout)
        viewer = [sys.executable, "-m", "rerun", str(cut), str(layout), "--renderer", "vulkan"]
        subprocess.run(
            # a screen larger than the window keeps the pointer (at its centre) off the views
            ["xvfb-run", "-a", "-s", "-screen 0 4000x3000x24", *viewer]
            + ["--window-size", "1500x900", "--screenshot-to", str(args.png.resolve())],
            check=True,
            timeout=300,
        )
    print(args.png)


if __name__ == "__main__":
    main()
