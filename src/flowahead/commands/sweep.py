"""The ``sweep`` verb: many worlds, delays and settings on Dask, with confidence intervals."""

from __future__ import annotations

from pathlib import Path

import typer


def summary_table(result):
    """The rich table printed at the end of a sweep: one row per condition."""
    from rich.table import Table

    from flowahead.evaluation.sweep_report import SUMMARY_HEADER, summary_rows

    table = Table(title="flowahead sweep: mean over worlds [95% CI]")
    for name in SUMMARY_HEADER:
        table.add_column(name, justify="left" if name == "condition" else "right")
    for row in summary_rows(result.summary):
        table.add_row(*(str(v) for v in row))
    table.caption = (
        f"{len(result.records)} cells: {result.reused} reused, {result.ran} run, "
        f"{len(result.failed)} failed; wall {result.wall_s:.0f} s"
    )
    return table


def register(app: typer.Typer) -> None:
    """Add the ``sweep`` verb to ``app``."""

    @app.command("sweep")
    def sweep(
        worlds: str = typer.Option(
            None,
            "--worlds",
            metavar="SEEDS",
            help="Simulated world seeds: a list and/or ranges, e.g. 0-19 or 3,4.",
        ),
        delays: str = typer.Option(
            "0.4",
            "--delays",
            metavar="SECONDS",
            help="Actuation delays of the simulated robot (s), e.g. 0.1,0.3.",
        ),
        sets: list[str] = typer.Option(
            None,
            "--set",
            metavar="NAME=V1,V2",
            help="Sweep a pipeline setting: NAME=V1,V2 (repeatable; lists inside a value "
            "use '+', e.g. anticipators=credit+td). Names: grid, flow_method, size_scale, "
            "novelty_level, max_components, action_encoding, covariance, mode, preset "
            "(default,paper), anticipators, horizon, "
            "max_delay_s, width, height, ...",
        ),
        recordings: str = typer.Option(
            None,
            "--recordings",
            metavar="GLOB",
            help="Also run on these Recordings (a glob, e.g. 'runs/*.h5').",
        ),
        preset: str = typer.Option(
            "default",
            "--preset",
            help="Forecaster of every cell: default or paper (--set values override it).",
        ),
        minutes: float = typer.Option(10.0, "--minutes", help="Learning minutes per cell."),
        test_minutes: float = typer.Option(3.0, "--test-minutes", help="Held-out minutes."),
        out: Path = typer.Option(Path("flowahead-sweep"), "--out", help="Sweep folder."),
        workers: int = typer.Option(
            None, "--workers", help="Local process workers (default: one per core)."
        ),
        scheduler: str = typer.Option(
            None,
            "--scheduler",
            metavar="ADDRESS",
            help="Use this Dask scheduler (tcp://host:8786; default $DASK_SCHEDULER_ADDRESS) "
            "instead of a local cluster.",
        ),
        report: bool = typer.Option(True, "--report/--no-report", help="Write OUT/report.html."),
        collect: bool = typer.Option(
            False,
            "--collect",
            help="Run nothing: write the tables and the report from the cells finished so "
            "far (while the sweep runs elsewhere, or after it was stopped).",
        ),
    ) -> None:
        """Run the pipeline on every cell of worlds x delays (or Recordings) x --set values.

        Each cell's run folder is OUT/cells/KEY (written whole or not at all); finished
        cells are reused when the sweep is run again, a failing cell leaves its traceback
        in OUT/cells/KEY/error.txt. Writes OUT/results.parquet (one row per cell),
        OUT/summary.json (means with 95% bootstrap CIs over worlds) and OUT/report.html.
        """
        from dataclasses import replace

        from rich.console import Console

        from flowahead.errors import InvalidParameterError
        from flowahead.evaluation.settings import ModelSettings, RunSettings
        from flowahead.evaluation.sweep import (
            CELLS,
            expand_recordings,
            parse_list,
            parse_sets,
            plan,
        )
        from flowahead.evaluation.sweep import run_sweep as run
        from flowahead.progress import say

        if out.exists() and not out.is_dir():
            raise InvalidParameterError(f"--out {out} is a file; a sweep writes a folder")
        if workers is not None and workers < 1:
            raise InvalidParameterError(f"--workers must be at least 1, got {workers}")
        world_list = parse_list(worlds, "--worlds", int) if worlds else ()
        delay_list = parse_list(delays, "--delays") if world_list else ()
        recs = expand_recordings(recordings) if recordings else ()
        base = replace(
            RunSettings(),
            minutes=minutes,
            test_minutes=test_minutes,
            model=ModelSettings.preset(preset),
        )
        cells = plan(
            base,
            worlds=world_list,
            delays=delay_list,
            recordings=recs,
            sets=parse_sets(sets or []),
        )
        say(f"[dim]{len(cells)} cells under {out / 'cells'}[/dim]")
        try:
            result = run(
                out,
                cells=cells,
                workers=workers,
                scheduler=scheduler,
                report=report,
                collect=collect,
            )
        except KeyboardInterrupt:
            Console(stderr=True).print(f"interrupted: finished cells are kept under {out / CELLS}")
            raise
        console = Console()
        console.print(summary_table(result))
        if result.unfinished:
            console.print(
                f"[yellow]{len(result.unfinished)} cells not finished[/yellow] (see summary.json)"
            )
        for f in result.failed:
            console.print(
                f"[red]failed[/red] {out / 'cells' / f['key'] / 'error.txt'}: {f['error']}"
            )
        console.print(f"results: {result.results_path}")
        console.print(f"summary: {out / 'summary.json'}")
        if report:
            console.print(f"report: {out / 'report.html'}")
