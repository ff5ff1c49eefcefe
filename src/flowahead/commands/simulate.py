"""The ``simulate`` verb: drive the simulated robot and write a Recording."""

from __future__ import annotations

from pathlib import Path

import typer

from flowahead.errors import InvalidParameterError


def topdown_path(out: Path) -> Path:
    """REC.topdown.png beside REC.h5."""
    return out.with_name(out.stem + ".topdown.png")


def register(app: typer.Typer) -> None:
    """Add the ``simulate`` verb to ``app``."""

    @app.command("simulate")
    def simulate_cmd(
        out: Path = typer.Option(..., "--out", help="Recording to write (HDF5, e.g. run.h5)."),
        minutes: float = typer.Option(1.0, "--minutes", help="Simulated duration in minutes."),
        world_seed: int = typer.Option(0, "--world-seed", help="Seed of the room."),
        rate: float = typer.Option(15.0, "--rate", help="Frame rate in Hz."),
        actuation_delay: float = typer.Option(
            0.4, "--actuation-delay", help="Transport delay from command to motion (s)."
        ),
        width: int = typer.Option(320, "--width", help="Image width in pixels."),
        height: int = typer.Option(240, "--height", help="Image height in pixels."),
        no_images: bool = typer.Option(
            False, "--no-images", help="Store no images or depth (no rendering: fast)."
        ),
        no_depth: bool = typer.Option(False, "--no-depth", help="Store images but no depth."),
        moving_obstacles: bool = typer.Option(
            False, "--moving-obstacles", help="Add a person-sized obstacle walking a path."
        ),
        driver_seed: int = typer.Option(
            None, "--driver-seed", help="Seed of the joystick driver (default: from the world)."
        ),
        video: bool = typer.Option(False, "--video", help="Also write REC.mp4 of the camera."),
    ) -> None:
        """Simulate the robot in a seeded room; write REC.h5 and REC.topdown.png beside it."""
        from flowahead.sim import SimConfig, bump_events, plot_topdown, simulate, write_video

        config = SimConfig(
            world_seed=world_seed,
            rate_hz=rate,
            width=width,
            height=height,
            actuation_delay_s=actuation_delay,
            moving_obstacles=moving_obstacles,
            driver_seed=driver_seed,
        )
        if out.suffix.lower() not in (".h5", ".hdf5"):
            raise InvalidParameterError(f"--out must end in .h5 or .hdf5, got '{out}'")
        from flowahead.files import check_output_file

        check_output_file(out)
        if video and no_images:
            raise InvalidParameterError("--video needs images; drop --no-images")
        path = simulate(
            config, minutes, out, images=not no_images, depth=not (no_images or no_depth)
        )
        from flowahead.io.recording import Recording

        rec = Recording.load(path)
        png = plot_topdown(rec, topdown_path(path))
        n_bumps = len(bump_events(rec.bump, rec.rate_hz))
        typer.echo(f"wrote {path} ({rec.n_frames} frames, {n_bumps} bumps) and {png}")
        if video:
            typer.echo(f"wrote {write_video(rec, path.with_suffix('.mp4'))}")
