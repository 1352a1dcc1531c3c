"""The ``spwrap`` command line: thin Typer commands over :mod:`spwrap.api`.

Every :class:`~spwrap.errors.SpwrapError` is shown as one line on stderr with exit code 1.
"""

from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path
from typing import Any, Optional

import typer
from rich.console import Console
from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                           TimeElapsedColumn, TimeRemainingColumn)
from rich.table import Table

from spwrap import api

try:  # typer vendors click since 0.2x; its usage errors derive from TyperException
    from typer import TyperException as CliError
except ImportError:  # pragma: no cover - older typer on real click
    from click import ClickException as CliError
from spwrap.errors import ConfigError, SpwrapError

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
            f"ep_len {m['mean_ep_length']:7.1f}  elo {m['elo']:7.1f}  episodes {m['episodes']:>4}  "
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
    cfg = None
    try:
        cfg = api.load_config(overrides or [], config)
        summary = api.run(cfg, reporter=reporter)
    except SpwrapError as exc:
        _fail(exc)
    except KeyboardInterrupt:
        where = cfg.run_dir if cfg is not None else "RUN"
        err.print(f"interrupted: the run keeps every completed phase; continue it with "
                  f"spwrap resume {where}", markup=False, highlight=False, soft_wrap=True)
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
        err.print(f"interrupted: the run keeps every completed phase; continue it with "
                  f"spwrap resume {run_dir}", markup=False, highlight=False, soft_wrap=True)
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


# --- evaluation --------------------------------------------------------------------------
class EpisodeProgress:
    """A transient progress bar of evaluation episodes (on stderr)."""

    def __init__(self, console: Console, quiet: bool) -> None:
        self.progress = None if quiet else Progress(
            TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
            TimeElapsedColumn(), console=console, transient=True)
        self.task: Any = None

    def __enter__(self) -> Any:
        if self.progress is None:
            return None
        self.progress.start()

        def update(done: int, total: int) -> None:
            if self.task is None:
                self.task = self.progress.add_task("episodes", total=total)
            self.progress.update(self.task, completed=done, total=total)
        return update

    def __exit__(self, *exc: Any) -> None:
        if self.progress is not None:
            self.progress.stop()


def _runs_and_options(args: list[str]) -> tuple[list[str], list[str]]:
    from spwrap.evaluation.options import split_runs_and_options

    return split_runs_and_options(args)


@app.command()
def tournament(
    run_dir: Path = typer.Argument(..., help="the run directory"),
    options: Optional[list[str]] = typer.Argument(
        None, help="every=3 episodes=3 seed=0 deterministic=true metric=win|length n_envs=64"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress display"),
) -> None:
    """Master tournament: every k-th version of each team against the other team's."""
    from spwrap.evaluation.tournament import rich_table

    try:
        with EpisodeProgress(err, quiet) as progress:
            res = api.tournament(run_dir, options or [], progress=progress)
    except SpwrapError as exc:
        _fail(exc)
    for m in res.matrices:
        out.print(rich_table(m))
        score = "-" if m.progress != m.progress else f"{m.progress:.3f}"
        out.print(f"progress score {m.teams[0]} vs {m.teams[1]}: {score} (share of cells won "
                  f"by the version trained later; ideal 1)", highlight=False)
    out.print(f"{res.played} episodes played, {res.cached} from the cache; matrix: "
              f"{res.run_dir / 'evaluation' / 'tournament.json'}", markup=False, highlight=False)
    for f in res.figures:
        out.print(f"heatmap: {f}", markup=False, highlight=False)


@app.command()
def crosstest(
    args: list[str] = typer.Argument(
        ..., help="two or more run directories, then episodes=3 search_radius=3 seed=0 "
                  "deterministic=true metric=win|length"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress display"),
) -> None:
    """Best version of each team of each run against the others: gains and a ranking."""
    from spwrap.evaluation.crosstest import rich_tables

    runs, options = _runs_and_options(args)
    try:
        with EpisodeProgress(err, quiet) as progress:
            res = api.crosstest(runs, options, progress=progress)
    except SpwrapError as exc:
        _fail(exc)
    for table in rich_tables(res):
        out.print(table)
    out.print(f"{res.played} episodes played, {res.cached} from the cache; saved: "
              f"{res.runs[0] / 'evaluation' / 'crosstest.json'}", markup=False, highlight=False)


@app.command()
def report(
    args: list[str] = typer.Argument(
        ..., help="one or more run directories, or one sweep directory, then "
                  "tournament/crosstest options and out=FOLDER"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress display"),
) -> None:
    """Write a self-contained HTML report and a Markdown summary of runs or of a sweep
    (grouped crosstest with 95% intervals over seeds, curves and progress per group)."""
    runs, options = _runs_and_options(args)
    try:
        with EpisodeProgress(err, quiet) as progress:
            res = api.report(runs, options, progress=progress)
    except SpwrapError as exc:
        _fail(exc)
    out.print(f"report: {res.html}", markup=False, highlight=False)
    out.print(f"summary: {res.markdown}", markup=False, highlight=False)
    out.print(f"{len(res.figures)} figures, {res.played} episodes played")


@app.command()
def play(
    run_dir: Path = typer.Argument(..., help="the run directory"),
    gif: Optional[Path] = typer.Option(None, "--gif", help="write the episode as a GIF (.gif)"),
    trajectory: Optional[Path] = typer.Option(None, "--trajectory",
                                              help="write a trajectory plot (.png, .pdf or .svg)"),
    version: Optional[list[str]] = typer.Option(
        None, "--version", "-v", help="TEAM=VERSION: a version id, an index in training "
                                      "order (-1 latest) or latest; repeat per team"),
    seed: int = typer.Option(0, "--seed", help="env reset seed"),
    stochastic: bool = typer.Option(False, "--stochastic", help="sample actions"),
    fps: float = typer.Option(10.0, "--fps", help="GIF frames per second"),
) -> None:
    """Play one episode between chosen versions; render it as a GIF."""
    try:
        versions: dict[str, str | int] = {}
        for item in version or []:
            team, sep, ref = item.partition("=")
            if not sep or not team or not ref:
                raise ConfigError(f"--version expects TEAM=VERSION (e.g. prey=3 or "
                                  f"predator=latest), got {item!r}")
            versions[team] = ref
        rec = api.play(run_dir, versions, gif=gif, trajectory=trajectory, seed=seed,
                       deterministic=not stochastic, fps=fps)
    except SpwrapError as exc:
        _fail(exc)
    players = ", ".join(f"{t}={p.version}" for t, p in rec.players.items())
    out.print(f"{players}: winner {rec.winner or 'none (draw)'} after {rec.length} steps",
              markup=False, highlight=False)
    if rec.gif is not None:
        out.print(f"gif: {rec.gif} ({len(rec.frames)} frames)", markup=False, highlight=False)
    if rec.trajectory_plot is not None:
        out.print(f"trajectory: {rec.trajectory_plot}", markup=False, highlight=False)


@app.command()
def export(
    run_dir: Path = typer.Argument(..., help="the run directory"),
    options: Optional[list[str]] = typer.Argument(
        None, help="team=TEAM (default: every team) version=latest|INDEX|ID "
                   "out=FILE.onnx (default: RUN/export/VERSION.onnx)"),
) -> None:
    """Write a version's deterministic policy as an ONNX model (needs spwrap[onnx])."""
    try:
        models = api.export(run_dir, options or [])
    except SpwrapError as exc:
        _fail(exc)
    for m in models:
        out.print(f"{m.team} {m.version}: {m.path} ({m.size / 1024:.1f} KiB; obs -> "
                  f"{m.output})", markup=False, highlight=False, soft_wrap=True)


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:  # noqa: ANN001
    err.print(f"warning: {message}", markup=False, highlight=False, soft_wrap=True)


def main() -> None:
    """The ``spwrap`` console script: usage errors too are one ``error:`` line, exit 1."""
    warnings.showwarning = _show_warning  # one line each, no source lines
    try:
        code = app(standalone_mode=False)
    except CliError as exc:  # a missing argument, an unknown option or command
        ctx = getattr(exc, "ctx", None)
        cmd = ctx.command_path if ctx is not None else "spwrap"
        msg = " ".join(exc.format_message().split())
        if not msg:  # no arguments at all: the help was shown
            sys.exit(0)
        err.print(f"error: {msg} (see {cmd} --help)", markup=False, highlight=False,
                  soft_wrap=True)
        sys.exit(1)
    except typer.Abort:
        sys.exit(130)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
