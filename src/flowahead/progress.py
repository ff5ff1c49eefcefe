"""One progress-bar style for every long step (rich), silenced by FLOWAHEAD_NO_PROGRESS=1."""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from typing import TypeVar

from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

T = TypeVar("T")


def progress_enabled() -> bool:
    """Whether progress bars are shown (off when FLOWAHEAD_NO_PROGRESS is set)."""
    return os.environ.get("FLOWAHEAD_NO_PROGRESS", "") in ("", "0")


def make_progress() -> Progress:
    """A rich Progress with the project's columns; disabled when progress is off."""
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        disable=not progress_enabled(),
        transient=False,
    )


def track(items: Iterable[T], description: str, total: int | None = None) -> Iterator[T]:
    """Iterate over ``items`` showing a progress bar named ``description``."""
    if total is None and hasattr(items, "__len__"):
        total = len(items)  # type: ignore[arg-type]
    with make_progress() as progress:
        task = progress.add_task(description, total=total)
        for item in items:
            yield item
            progress.advance(task)


def say(message: str) -> None:
    """Print a rich-markup status line on stderr (silent when progress is off)."""
    if progress_enabled():
        from rich.console import Console

        Console(stderr=True).print(message)
