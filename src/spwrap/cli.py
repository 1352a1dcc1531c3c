"""The ``spwrap`` command line: thin Typer commands over :mod:`spwrap.api`.

Every :class:`~spwrap.errors.SpwrapError` is shown as one line on stderr with exit code 1.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any, Optional

import typer
from rich.console import Console
from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                           TimeElapsedColumn, TimeRemainingColumn)
from rich.table import Table

from spwrap import api
from spwrap.errors import SpwrapError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Self-play reinforcement learning for competitive PettingZoo envs.")
out = Console()
err = Console(stderr=True)


class RichReporter:
    """Progress bar plus one line per finished phase."""

    def __init__(self, console: Console) -> None:
        self.console = console
        self.progress = Progress(TextColumn("{task.description}"), BarColumn(),
                                 MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn(),
                                 console=console, transient=True)
        self.task: Any = None

    def start(self, total_steps: int, done_steps: int) -> None:
        self.progress.start()
        self.task = self.progress.add_task("training", total=total_steps, completed=done_steps)

    def advance(self, steps: int, description: str) -> None:
        self.progress.update(self.task, advance=steps, description=description)

    def phase_done(self, m: dict[str, Any]) -> None:
        self.console.print(
            f"round {m['round']:>3} {m['team']:<10} p{m['population']} "
            f"win {m['win_rate']:.2f}  reward {m['mean_reward']:9.2f}  "
            f"ep_len {m['mean_ep_length']:7.1f}  episodes {m['episodes']:>4}  "
            f"{m['seconds']:.1f}s", soft_wrap=True, highlight=False)

    def stop(self) -> None:
        self.progress.stop()


def _fail(exc: BaseException) -> None:
    err.print(f"error: {exc}", markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(1)


def _print_summary(summary: dict[str, Any]) -> None:
    out.print(f"run: {summary['run_dir']}", markup=False, highlight=False)
    out.print(f"{summary['rounds']} rounds, {summary['versions']} versions, "
              f"{summary['episodes']} episodes in {summary['seconds']:.1f}s")
    for team, t in summary["teams"].items():
        wr = "-" if t["last_win_rate"] is None else f"{t['last_win_rate']:.2f}"
        ln = "-" if t["last_mean_ep_length"] is None else f"{t['last_mean_ep_length']:.1f}"
        out.print(f"  {team}: {t['versions']} versions, last round win rate {wr}, "
                  f"mean episode length {ln}", highlight=False)


@app.command(context_settings={"ignore_unknown_options": True})
def run(
    overrides: Optional[list[str]] = typer.Argument(None, help="key=value settings, e.g. env=arena rounds=10"),
    config: Optional[Path] = typer.Option(None, "--config", "-c", help="YAML or TOML config file"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress display"),
) -> None:
    """Train a self-play run to the end and print its directory and a summary."""
    reporter = None if quiet else RichReporter(err)
    try:
        summary = api.run(overrides or [], config_file=config, reporter=reporter)
    except SpwrapError as exc:
        _fail(exc)
    except KeyboardInterrupt:
        err.print("interrupted: the run keeps every completed phase; continue it with "
                  "spwrap resume RUN")
        raise typer.Exit(130)
    _print_summary(summary)


@app.command()
def resume(
    run_dir: Path = typer.Argument(..., help="the run directory"),
    overrides: Optional[list[str]] = typer.Argument(None, help="rounds=N to train further"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress display"),
) -> None:
    """Continue an interrupted run from its last complete phase."""
    reporter = None if quiet else RichReporter(err)
    try:
        summary = api.resume(run_dir, overrides or [], reporter=reporter)
    except SpwrapError as exc:
        _fail(exc)
    except KeyboardInterrupt:
        err.print(f"interrupted: continue with spwrap resume {run_dir}")
        raise typer.Exit(130)
    _print_summary(summary)


@app.command()
def plugins(as_json: bool = typer.Option(False, "--json", help="print JSON")) -> None:
    """List the registered samplers, backends and env packs."""
    try:
        data = api.plugins()
    except SpwrapError as exc:
        _fail(exc)
    if as_json:
        sys.stdout.write(json.dumps(data, indent=2) + "\n")
        return
    table = Table("name", "kind", "package", "version")
    for kind, key in (("sampler", "samplers"), ("backend", "backends"), ("env pack", "env_packs")):
        for item in data[key]:
            table.add_row(item["name"], kind, item["package"], item["version"])
    out.print(table)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
