"""The terminal side shared by the ``spwrap`` commands: the two consoles (results on
stdout, progress and messages on stderr), the arguments several commands take (:data:`RunDir`,
:data:`Quiet`), the one-line ``error:`` and ``interrupted:`` exits, the progress bars of
evaluation episodes and stages, and evaluation's notices as ``warning:`` lines.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any, NoReturn

import typer
from rich.console import Console, ConsoleDimensions
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
)

from spwrap.errors import ConfigError
from spwrap.training.progress import interactive

#: The run directory argument of the commands that take one run.
RunDir = Annotated[Path, typer.Argument(help="the run directory")]
#: ``--quiet``/``-q`` of the commands with a progress display.
Quiet = Annotated[bool, typer.Option("--quiet", "-q", help="no progress display")]

#: The width of a console that is no terminal (a pipe, a file) where ``COLUMNS`` sets none.
PIPE_WIDTH = 1000


class CommandConsole(Console):
    """A rich console for the commands' output: printed lines never wrap (a path stays whole
    on its line for the terminal to wrap and for ``grep`` to find), and where the output is
    no terminal and ``COLUMNS`` is not set, tables take their natural width up to
    :data:`PIPE_WIDTH` instead of rich's 80 columns."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(soft_wrap=True, **kwargs)

    @property
    def size(self) -> ConsoleDimensions:
        size = Console.size.fget(self)  # type: ignore[attr-defined]
        if self.is_terminal or os.environ.get("COLUMNS", "").isdigit():
            return size
        return ConsoleDimensions(max(size.width, PIPE_WIDTH), size.height)

    @size.setter
    def size(self, new_size: tuple[int, int]) -> None:
        Console.size.fset(self, new_size)  # type: ignore[attr-defined]


out = CommandConsole()
err = CommandConsole(stderr=True)


def fail(exc: BaseException) -> None:
    """End the command at its edge: ``exc`` as one ``error:`` line on stderr, exit code 1,
    no traceback (every command catches :class:`~spwrap.errors.SpwrapError` into this)."""
    err.print(f"error: {exc}", markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(1)


def interrupted(keeps: str, resume: str, code: int = 130) -> NoReturn:
    """End a command that Ctrl-C (or SIGTERM) stopped: what the work ``keeps`` and the
    command that continues it (``resume``) as one ``interrupted:`` line on stderr, exit code
    ``code`` (130 for Ctrl-C, 143 for SIGTERM)."""
    err.print(
        f"interrupted: {keeps}; continue {resume}", markup=False, highlight=False, soft_wrap=True
    )
    raise typer.Exit(code) from None


def one_config(files: list[Path] | None) -> Path | None:
    """The one ``--config FILE`` of ``run`` and ``sweep``: given twice, the second would
    silently replace the first, so it is refused (put further settings as key=value)."""
    if not files:
        return None
    if len(files) > 1:
        raise ConfigError(
            f"--config is given {len(files)} times ({', '.join(map(str, files))}); give one "
            f"config file, and further settings as key=value (they win over the file)"
        )
    return files[0]


class StageProgress:
    """A transient progress bar per stage of a command (``spwrap play``: the steps played,
    then the GIF's frames written), on stderr where
    :func:`~spwrap.training.progress.interactive`; ``total`` None is a count with no end."""

    def __init__(self, console: Console, quiet: bool) -> None:
        self.progress = (
            None
            if quiet or not interactive(console)
            else Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                console=console,
                transient=True,
            )
        )
        self.tasks: dict[str, Any] = {}

    def __enter__(self) -> Any:
        if self.progress is None:
            return None
        self.progress.start()
        progress = self.progress

        def update(stage: str, done: int, total: int | None) -> None:
            if stage not in self.tasks:
                self.tasks[stage] = progress.add_task(stage, total=total)
            progress.update(self.tasks[stage], completed=done, total=total)

        return update

    def __exit__(self, *exc: Any) -> None:
        if self.progress is not None:
            self.progress.stop()


class EpisodeProgress(StageProgress):
    """A transient progress bar of evaluation episodes: the one stage ``episodes``, updated
    as ``update(done, total)``."""

    def __enter__(self) -> Any:
        stage = super().__enter__()
        if stage is None:
            return None

        def update(done: int, total: int) -> None:
            stage("episodes", done, total)

        return update


@contextmanager
def notices() -> Iterator[None]:
    """Evaluation's notices (every episode of some matches the same episode) as one
    ``warning:`` line each on stderr, once per command, however often they were raised;
    other warnings are shown as usual."""
    from spwrap.evaluation.scoring import IdenticalEpisodes

    seen: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always", IdenticalEpisodes)
            yield
    finally:
        messages = dict.fromkeys(str(w.message) for w in seen if w.category is IdenticalEpisodes)
        for w in seen:
            if w.category is not IdenticalEpisodes:
                warnings.showwarning(w.message, w.category, w.filename, w.lineno)
        for msg in messages:
            err.print(f"warning: {msg}", markup=False, highlight=False, soft_wrap=True)
