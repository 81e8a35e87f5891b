"""Progress on standard error while a command works: a spinner or a bar, and a solver's log.

Every wait longer than a couple of seconds shows what is going on, on standard error so that
standard output stays the result, and nothing at all under ``--json``. A command opens
:func:`progress` around its long step and moves it on with the :class:`Tracker` it gets;
the loggers it names (a solver's rounds, at DEBUG) are printed above the spinner as they
come, so ``racesim lap nash`` shows each best-response round without ``--verbose``.

>>> with progress("counting", total=3, quiet=True) as p:
...     for _ in range(3):
...         p.advance()
>>> p.done
3
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Sequence
from contextlib import contextmanager

from rich.console import Console, RenderableType
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    SpinnerColumn,
    Task,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.text import Text


class Tracker:
    """What a command moves on while it works (see :func:`progress`)."""

    def __init__(self, bar: Progress, task: TaskID) -> None:
        self._bar, self._task = bar, task
        self.done = 0
        """Steps completed so far."""

    def advance(self, steps: int = 1) -> None:
        """``steps`` more steps are done."""
        self.done += steps
        self._bar.advance(self._task, steps)

    def stage(self, description: str, total: int | None = None) -> None:
        """A new stage of the work: its description and, for a bar, its number of steps."""
        self.done = 0
        self._bar.reset(self._task, description=description, total=total)

    def note(self, line: str) -> None:
        """A line printed above the spinner (and kept when it goes)."""
        self._bar.console.print(line, highlight=False, markup=False)


class _Forward(logging.Handler):
    """Prints a logger's records through the tracker, one line each."""

    def __init__(self, tracker: Tracker) -> None:
        super().__init__(logging.DEBUG)
        self.tracker = tracker

    def emit(self, record: logging.LogRecord) -> None:
        self.tracker.note(f"  {record.getMessage()}")


class _Counted(ProgressColumn):
    """A column shown only while the task counts steps (a bar), blank under a spinner."""

    def __init__(self, inner: ProgressColumn) -> None:
        super().__init__()
        self.inner = inner

    def render(self, task: Task) -> RenderableType:
        return self.inner.render(task) if task.total is not None else Text("")


@contextmanager
def progress(description: str, *, quiet: bool, total: int | None = None,
             loggers: Sequence[str] = ()) -> Iterator[Tracker]:
    """Show ``description`` with a spinner (or a bar of ``total`` steps) on standard error.

    Args:
        description: what the command is doing.
        quiet: show nothing (``--json``).
        total: steps of a bar; None: a spinner with the elapsed time.
        loggers: names of loggers whose DEBUG records are printed above the spinner while
            it runs (their levels are restored after).
    """
    console = Console(stderr=True, quiet=quiet)
    columns = [SpinnerColumn(), TextColumn("{task.description}"), _Counted(BarColumn()),
               _Counted(MofNCompleteColumn()), TimeElapsedColumn(), _Counted(TextColumn("left")),
               _Counted(TimeRemainingColumn())]
    # Off a terminal (a log file, a test) there is no spinner to draw, only the lines.
    with Progress(*columns, console=console, transient=True, disable=not console.is_terminal) as bar:
        tracker = Tracker(bar, bar.add_task(description, total=total))
        attached = []
        if not quiet:
            for name in loggers:
                log = logging.getLogger(name)
                handler = _Forward(tracker)
                attached.append((log, handler, log.level))
                log.addHandler(handler)
                log.setLevel(logging.DEBUG)
        try:
            yield tracker
        finally:
            for log, handler, level in attached:
                log.removeHandler(handler)
                log.setLevel(level)
