"""The progress of a training run on a terminal: what ``spwrap run`` shows on stderr, and what
:func:`spwrap.api.run` shows when asked with SB3's words (``verbose=1``, ``progress_bar=True``).

:class:`ConsoleReporter` fills the trainer's :class:`~spwrap.training.trainer.Reporter`: a
transient rich progress bar of the run's env steps, and one line per finished phase (round,
team, win rate, mean reward, mean episode length, online Elo, episodes, seconds).

Example:
    >>> from spwrap import api
    >>> api.run(["env=toy", "rounds=2"], verbose=1, progress_bar=True)  # doctest: +SKIP
    round   0 predator   p0 win 0.50  reward      1.25  ep_len    12.0  elo  1003.2 ...
"""

from __future__ import annotations

from typing import Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)


def interactive(console: Console) -> bool:
    """Whether a live display (a progress bar) shows on ``console``: a terminal or a
    notebook. Elsewhere (a pipe, a file, a CI log) it is left out: rich would leave a blank
    line where the bar was."""
    return bool(console.is_terminal or console.is_jupyter)


def phase_line(m: dict[str, Any]) -> str:
    """One finished phase's metrics (a row of ``metrics.csv``) as one line."""

    def num(key: str, width: int, digits: int) -> str:  # no episode: None, shown "-"
        v = m[key]
        return f"{v:{width}.{digits}f}" if v is not None else f"{'-':>{width}}"

    return (
        f"round {m['round']:>3} {m['team']:<10} p{m['population']} "
        f"win {num('win_rate', 0, 2)}  reward {num('mean_reward', 9, 2)}  "
        f"ep_len {num('mean_ep_length', 7, 1)}  elo {m['elo']:7.1f}  "
        f"episodes {m['episodes']:>4}  {m['seconds']:.1f}s"
    )


class ConsoleReporter:
    """A progress bar of the run's env steps (``bar``) and one line per finished phase
    (``lines``) on ``console``.

    Args:
        console: where to write (``spwrap run``: stderr; :func:`spwrap.api.run`: stdout, as
            SB3 prints its logs).
        bar: show the transient progress bar (where :func:`interactive`: on a terminal or in
            a notebook, not in a file or a pipe).
        lines: print one line per finished phase.
    """

    def __init__(self, console: Console, bar: bool = True, lines: bool = True) -> None:
        self.console = console
        self.lines = lines
        self.progress = (
            Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                TimeRemainingColumn(),
                console=console,
                transient=True,
            )
            if bar and interactive(console)
            else None
        )
        self.task: Any = None

    def start(self, total_steps: int, done_steps: int) -> None:
        if self.progress is not None:
            self.progress.start()
            self.task = self.progress.add_task("training", total=total_steps, completed=done_steps)

    def advance(self, steps: int, description: str) -> None:
        if self.progress is not None:
            self.progress.update(self.task, advance=steps, description=description)

    def phase_done(self, m: dict[str, Any]) -> None:
        if self.lines:
            self.console.print(phase_line(m), soft_wrap=True, highlight=False, markup=False)

    def stop(self) -> None:
        if self.progress is not None:
            self.progress.stop()


def api_reporter(verbose: int, progress_bar: bool) -> ConsoleReporter | None:
    """The reporter of :func:`spwrap.api.run` and :func:`spwrap.api.resume`, following SB3's
    convention: ``verbose=0`` (the default) prints nothing, ``verbose >= 1`` one line per
    finished phase; ``progress_bar=True`` adds the progress bar, as in SB3's
    ``learn(progress_bar=True)``. ``None`` when both are off.

    Raises:
        ConfigError: ``verbose`` is not an int >= 0 or ``progress_bar`` not a bool.
    """
    from spwrap.errors import ConfigError

    if isinstance(verbose, bool) or not isinstance(verbose, int) or verbose < 0:
        raise ConfigError(
            f"verbose={verbose!r}: give 0 (silent, the default) or 1 (a line per phase)"
        )
    if not isinstance(progress_bar, bool):
        raise ConfigError(f"progress_bar={progress_bar!r}: give True or False")
    if not verbose and not progress_bar:
        return None
    return ConsoleReporter(Console(), bar=progress_bar, lines=verbose >= 1)
