"""The one progress-bar layout of every long job (collection, training, sweeps), with rich."""

from __future__ import annotations

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

__all__ = ["progress_bar"]


def progress_bar(
    *extra: ProgressColumn,
    unit: str | None = None,
    enabled: bool = True,
    console: Console | None = None,
) -> Progress:
    """``description  bar  done/total [unit]  elapsed  remaining  [extra columns]``; a no-op
    when not ``enabled``. Use it as a context manager, like any rich ``Progress``."""
    columns = [
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        *([TextColumn(unit)] if unit else []),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        *extra,
    ]
    return Progress(*columns, console=console, disable=not enabled, transient=False)
