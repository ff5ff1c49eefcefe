"""A top-down map of a simulated run: the room, the path driven and every bump."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon

from flowahead.errors import RecordingError
from flowahead.files import atomic_path
from flowahead.io.recording import Recording
from flowahead.sim.events import bump_events
from flowahead.sim.world import RoomLayout, generate_room

PIECE_COLOURS = {
    "wall": "#555555",
    "partition": "#777777",
    "box": "#d9a441",
    "cabinet": "#8c5a2b",
    "table": "#b7824a",
    "cylinder": "#8aa0b0",
    "seat": "#a05a7a",
}


def robot_path(recording: Recording) -> np.ndarray:
    """(N, 2) x, y of the robot: from camera poses, else dead reckoning from the encoders.

    Dead reckoning starts at the Recording's ``start_pose`` attribute.
    """
    if recording.camera_pose is not None:
        return np.asarray(recording.camera_pose)[:, :2, 3]
    if "start_pose" not in recording.attrs:
        raise RecordingError("recording has neither 'camera_pose' nor a 'start_pose' attribute")
    x, y, yaw = (float(v) for v in np.asarray(recording.attrs["start_pose"]).ravel())
    dt = 1.0 / recording.rate_hz
    path = np.empty((recording.n_frames, 2))
    for n, (v, w) in enumerate(np.asarray(recording.velocity, dtype=float)):
        path[n] = x, y
        x += v * np.cos(yaw) * dt
        y += v * np.sin(yaw) * dt
        yaw += w * dt
    return path


def draw_room(ax, layout: RoomLayout) -> None:
    """Draw the room's floor outline and pieces on a matplotlib Axes (metres)."""
    ax.add_patch(
        Polygon(
            [
                (-layout.width / 2, -layout.depth / 2),
                (layout.width / 2, -layout.depth / 2),
                (layout.width / 2, layout.depth / 2),
                (-layout.width / 2, layout.depth / 2),
            ],
            closed=True,
            facecolor="#f4f1ea",
            edgecolor="none",
            zorder=0,
        )
    )
    for piece in layout.pieces:
        colour = PIECE_COLOURS.get(piece.kind, "#999999")
        if piece.kind == "cylinder":
            patch = Circle(piece.center, piece.half[0], facecolor=colour, edgecolor="k", lw=0.5)
        else:
            patch = Polygon(piece.corners(), closed=True, facecolor=colour, edgecolor="k", lw=0.5)
        ax.add_patch(patch)
    margin = 0.3
    ax.set_xlim(-layout.width / 2 - margin, layout.width / 2 + margin)
    ax.set_ylim(-layout.depth / 2 - margin, layout.depth / 2 + margin)
    ax.set_aspect("equal")


def plot_topdown(recording_or_path: Recording | str | Path, out_png: str | Path) -> Path:
    """Write a PNG of the room (regenerated from ``world_seed``), the path and the bumps.

    Parameters
    ----------
    recording_or_path : Recording or path-like
        A simulated Recording (it must carry the ``world_seed`` attribute).
    out_png : path-like
        Destination image, written atomically.

    Returns
    -------
    Path
        ``out_png``.
    """
    rec = (
        recording_or_path
        if isinstance(recording_or_path, Recording)
        else Recording.load(recording_or_path)
    )
    if "world_seed" not in rec.attrs:
        raise RecordingError("recording has no 'world_seed' attribute: not a simulated run")
    layout = generate_room(int(rec.attrs["world_seed"]))
    path = robot_path(rec)
    fig = Figure(figsize=(7, 7 * layout.depth / layout.width + 0.6), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    draw_room(ax, layout)
    if bool(rec.attrs.get("moving_obstacles", False)):
        a, b = layout.walker_path
        ax.plot([a[0], b[0]], [a[1], b[1]], ls="--", color="#c03030", lw=1, label="walker")
    ax.plot(path[:, 0], path[:, 1], color="#1f5fbf", lw=0.8, alpha=0.8, label="path")
    ax.plot(*path[0], marker="o", color="#1f9f3f", ms=7, ls="none", label="start")
    events = bump_events(np.asarray(rec.bump), rec.rate_hz)
    if events.size:
        ax.plot(
            path[events, 0],
            path[events, 1],
            marker="x",
            color="#d62020",
            ms=8,
            mew=2,
            ls="none",
            label=f"bumps ({events.size})",
        )
    minutes = rec.n_frames / rec.rate_hz / 60.0
    ax.set_title(f"world {layout.seed}: {minutes:.1f} min, {events.size} bumps")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right", fontsize=7, framealpha=0.8)
    fig.tight_layout()
    out_png = Path(out_png)
    with atomic_path(out_png) as tmp:
        fig.savefig(tmp, format="png")
    return out_png
