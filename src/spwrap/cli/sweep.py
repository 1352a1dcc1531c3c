"""``spwrap sweep``: the command, the live table of the sweep's runs on stderr
(:class:`SweepProgress`) and the final table, the grouped crosstest and what failed.
Registered on the app by :mod:`spwrap.cli.root` (with ``ignore_unknown_options``, as ``run``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer
from rich.console import Console
from rich.table import Table

from spwrap import api
from spwrap.cli.console import EpisodeProgress, err, fail, interrupted, one_config, out
from spwrap.errors import SpwrapError, Terminated


def _win_text(rates: dict[str, float]) -> str:
    return " ".join(f"{t} {w:.2f}" for t, w in rates.items()) or "-"


def _secs(s: float | None) -> str:
    if s is None:
        return "-"
    m, sec = divmod(int(s), 60)
    return (
        f"{s:.1f}s"
        if s < 60
        else f"{m // 60}:{m % 60:02d}:{sec:02d}"
        if m >= 60
        else f"{m}:{sec:02d}"
    )


def _steps(n: int) -> str:
    return f"{n / 1e6:.1f}M" if n >= 1e6 else f"{n / 1e3:.1f}k" if n >= 1e4 else str(n)


def _time_text(row: Any) -> str:
    return "earlier" if row.status == "done" and not row.trained else _secs(row.elapsed)


def _sweep_table(rows: list[Any], final: bool = False) -> Table:
    """The runs of a sweep: live (status, round, steps, elapsed, win rates) or at the end."""
    width = min(48, max([len(r.name) for r in rows] + [3]))
    table = Table(title=None if final else "sweep", title_justify="left")
    table.add_column("run", min_width=width, no_wrap=True, overflow="fold")
    for name in ("status", "round", "steps", "time" if final else "elapsed"):
        table.add_column(name, no_wrap=True)
    teams = list(dict.fromkeys(t for r in rows for t in r.win_rates))
    for team in teams:  # the last round's win rate of each team
        table.add_column(team, justify="right")
    if teams:
        table.caption = f"{', '.join(teams)}: each team's win rate in the last round"
    notes = not final and any(r.error for r in rows)  # at the end: error lines below
    if notes:
        table.add_column("note", no_wrap=True, overflow="ellipsis", max_width=60)
    styles = {
        "done": "green",
        "failed": "red",
        "running": "cyan",
        "in use": "yellow",
        "interrupted": "yellow",
    }
    for r in rows:
        cells = [
            r.name,
            f"[{styles.get(r.status, 'default')}]{r.status}[/]",
            f"{r.round}/{r.rounds}",
            _steps(r.steps),
            _time_text(r),
            *(f"{r.win_rates[t]:.2f}" if t in r.win_rates else "-" for t in teams),
        ]
        if notes:
            cells.append(r.error or "")
        table.add_row(*cells)
    return table


class SweepProgress:
    """A live table of a sweep's runs on stderr, refreshed as the driver polls their
    directories; with ``-q`` (or no terminal) one line per run as it ends. Then, for the
    grouped crosstest, a bar of its episodes."""

    def __init__(self, console: Console, quiet: bool) -> None:
        self.console = console
        self.quiet = quiet
        self.live: Any = None
        self.sweep_dir: Path | None = None
        self.episodes = EpisodeProgress(console, quiet)
        self._bar: Any = None

    def start(self, sweep_dir: Path, rows: list[Any]) -> None:
        from rich.live import Live

        self.sweep_dir = sweep_dir
        self.console.print(f"sweep: {sweep_dir} ({len(rows)} runs)", markup=False, highlight=False)
        if not self.quiet and self.console.is_terminal:
            self.live = Live(
                _sweep_table(rows), console=self.console, transient=True, auto_refresh=False
            )
            self.live.start()

    def update(self, rows: list[Any]) -> None:
        if self.live is not None:
            self.live.update(_sweep_table(rows), refresh=True)

    def run_ended(self, row: Any) -> None:
        if self.live is not None:
            return
        if row.status == "done":
            what = (
                "finished before, skipped"
                if not row.trained
                else f"round {row.round}/{row.rounds}, {_steps(row.steps)} steps, "
                f"{_secs(row.elapsed)}, win {_win_text(row.win_rates)}"
            )
            line = f"done    {row.name}: {what}"
        else:
            line = f"{row.status:<7} {row.name}: {row.error}"
        self.console.print(line, markup=False, highlight=False, soft_wrap=True)

    def stop(self) -> None:
        if self.live is not None:
            self.live.stop()
            self.live = None

    def crosstest_progress(self, done: int, total: int) -> None:
        if self._bar is None:
            self._bar = self.episodes.__enter__()
        if self._bar is not None:
            self._bar(done, total)

    def close(self) -> None:
        self.stop()
        self.episodes.__exit__()


def sweep(
    overrides: list[str] | None = typer.Argument(
        None,
        help="KEY=V1,V2 (a grid axis), KEY=VALUE (every run), and the sweep's own "
        "sweep_dir=DIR executor=local|ray max_parallel=N threads=1 crosstest=true "
        "ray.address=auto ray.num_cpus_per_run=1",
    ),
    config: list[Path] | None = typer.Option(
        None, "--config", "-c", help="a sweep file (base: and grid:) or a run config file"
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="one line per run as it ends"),
) -> None:
    """Train a grid of runs, in parallel; run it again to continue it."""
    display = SweepProgress(err, quiet)
    try:
        res = api.sweep(
            overrides or [],
            one_config(config),
            display=display,
            progress=display.crosstest_progress,
        )
    except SpwrapError as exc:
        fail(exc)
    except KeyboardInterrupt as exc:
        where = display.sweep_dir or "SWEEP"
        interrupted(
            "every run keeps its committed phases",
            f"the sweep with spwrap sweep sweep_dir={where}",
            143 if isinstance(exc, Terminated) else 130,
        )
    finally:
        display.close()
    out.print(_sweep_table(res.rows, final=True))
    trained = sum(r.trained for r in res.rows)
    out.print(
        f"sweep: {res.dir}: {sum(r.status == 'done' for r in res.rows)} of "
        f"{len(res.rows)} runs done ({trained} trained now) in {res.seconds:.1f}s",
        markup=False,
        highlight=False,
    )
    if res.crosstest is not None:
        from spwrap.evaluation.grouped import rich_grouped_tables

        for table in rich_grouped_tables(res.crosstest):
            out.print(table)
        out.print(f"grouped crosstest: {res.dir / 'crosstest.json'}", markup=False, highlight=False)
    elif res.crosstest_note and res.crosstest_note != "crosstest=false":
        out.print(
            f"grouped crosstest: not computed ({res.crosstest_note})",
            markup=False,
            highlight=False,
            soft_wrap=True,
        )
    for r in res.rows:
        for w in r.warnings[:3]:
            err.print(f"warning: {r.name}: {w}", markup=False, highlight=False, soft_wrap=True)
    if res.ok:
        return
    again = f"spwrap sweep sweep_dir={res.dir}"
    for r in res.rows:
        if r.status in ("failed", "in use"):
            err.print(
                f"{r.status}: {r.name}: {r.error}", markup=False, highlight=False, soft_wrap=True
            )
    parts = []
    if res.failed:
        parts.append(
            f"{len(res.failed)} of {len(res.rows)} runs failed "
            f"({', '.join(r.name for r in res.failed[:3])}"
            f"{', ...' if len(res.failed) > 3 else ''}): the others went on; fix the "
            f"cause and continue with {again}"
        )
    if res.in_use:
        n = len(res.in_use)
        parts.append(
            f"{n} run{' is' if n == 1 else 's are'} in use by another process: run "
            f"{again} again once it ends"
        )
    err.print(f"error: {'; '.join(parts)}", markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(1)
