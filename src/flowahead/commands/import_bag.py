"""``flowahead import-bag``: ROS1 .bag / ROS2 (sqlite3, MCAP) bags to a Recording."""

from __future__ import annotations

import warnings
from collections import Counter
from pathlib import Path

import typer

HELP = """Import ROS bags into a Recording on the camera's clock.

BAG...: ROS1 .bag files, ROS2 bag folders, or .db3/.mcap files; several are consecutive \
pieces of one run (split bags), merged in time order. Topics not named are found by \
message type (Image/CompressedImage, Twist/TwistStamped, Odometry, kobuki BumperEvent / \
RosAria BumperState / std_msgs Bool, CameraInfo). One frame per image message, or per \
--rate tick; command, velocity and bump are the latest value at or before each frame.
"""


def import_bag(
    bags: list[Path] = typer.Argument(
        ..., help="Bag files or ROS2 bag folders.", metavar="BAG", show_default=False
    ),
    out: Path = typer.Option(..., "--out", "-o", help="Recording to write (HDF5)."),
    image_topic: str | None = typer.Option(None, "--image-topic", help="Image topic."),
    cmd_topic: str | None = typer.Option(None, "--cmd-topic", help="Twist command topic."),
    odom_topic: str | None = typer.Option(None, "--odom-topic", help="Odometry topic."),
    bump_topic: str | None = typer.Option(None, "--bump-topic", help="Bumper topic."),
    camera_info_topic: str | None = typer.Option(
        None, "--camera-info-topic", help="CameraInfo topic (default: beside the images)."
    ),
    rate: float | None = typer.Option(
        None, "--rate", help="Resample to this frame rate in Hz (default: every image)."
    ),
    no_cmd: bool = typer.Option(
        False, "--no-cmd", help="Import a bag without commands (command NaN, action -1)."
    ),
    cmd_timeout: float | None = typer.Option(
        None, "--cmd-timeout", help="Seconds after which a command no longer repeated is stop."
    ),
    clock: str = typer.Option(
        "receive",
        "--clock",
        help="Message times: 'receive' (when recorded) or 'header' (stamps where present).",
    ),
    max_gap: float | None = typer.Option(
        None,
        "--max-gap",
        help="Seconds between images that make a pause (default 2.5 frame periods).",
    ),
) -> None:
    """Import ROS bags into a Recording."""
    from flowahead.io.actions import ACTION_NAMES
    from flowahead.io.bags import import_bags
    from flowahead.io.recording import Recording

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        path = import_bags(
            bags,
            out,
            image_topic=image_topic,
            cmd_topic=cmd_topic,
            odom_topic=odom_topic,
            bump_topic=bump_topic,
            camera_info_topic=camera_info_topic,
            rate_hz=rate,
            require_cmd=not no_cmd,
            cmd_timeout_s=cmd_timeout,
            clock=clock,  # type: ignore[arg-type]  # checked by import_bags
            max_gap_s=max_gap,
        )
    for warning in caught:
        typer.echo(f"warning: {warning.message}", err=True)
    rec = Recording.load(path)
    a = rec.attrs
    actions = Counter(ACTION_NAMES[i] if i >= 0 else "continuous" for i in rec.action.tolist())
    typer.echo(
        f"wrote {path}: {rec.n_frames} frames {a['width']}x{a['height']} at "
        f"{rec.rate_hz:.2f} Hz, {int(rec.bump.sum())} bump frames, actions "
        + ", ".join(f"{name} {count}" for name, count in actions.most_common())
    )
    topics = [f"{k.removesuffix('_topic')} {v}" for k, v in a.items() if k.endswith("_topic")]
    typer.echo("topics: " + ", ".join(topics))
    starts = rec.segment_starts
    if starts.size:
        pauses = ", ".join(
            f"{rec.time[i] - rec.time[i - 1]:.1f} s at {rec.time[i - 1]:.1f} s" for i in starts
        )
        typer.echo(f"{starts.size + 1} segments; pauses (no frame made in them): {pauses}")


def register(app: typer.Typer) -> None:
    """Add the ``import-bag`` verb to the ``flowahead`` command."""
    app.command("import-bag", help=HELP)(import_bag)
