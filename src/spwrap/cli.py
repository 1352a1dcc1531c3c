"""The ``spwrap`` command line: thin Typer commands over :mod:`spwrap.api`.

Every :class:`~spwrap.errors.SpwrapError` is shown as one line on stderr with exit code 1.
"""

from __future__ import annotations

import json
import sys
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import typer
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from spwrap import api

try:  # typer vendors click since 0.2x; its usage errors derive from TyperException
    from typer import TyperException as CliError
except ImportError:  # pragma: no cover - older typer on real click
    from click import ClickException as CliError  # type: ignore[assignment]
from spwrap.errors import ConfigError, SpwrapError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Self-play reinforcement learning for competitive PettingZoo envs.",
)
out = Console()
err = Console(stderr=True)


class RichReporter:
    """Progress bar plus one line per finished phase."""

    def __init__(self, console: Console) -> None:
        self.console = console
        self.progress = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
            console=console,
            transient=True,
        )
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
            f"{m['seconds']:.1f}s",
            soft_wrap=True,
            highlight=False,
        )

    def stop(self) -> None:
        self.progress.stop()


def _fail(exc: BaseException) -> None:
    err.print(f"error: {exc}", markup=False, highlight=False, soft_wrap=True)
    raise typer.Exit(1)


def _print_summary(summary: dict[str, Any]) -> None:
    out.print(f"run: {summary['run_dir']}", markup=False, highlight=False)
    out.print(
        f"{summary['rounds']} rounds, {summary['versions']} versions, "
        f"{summary['episodes']} episodes in {summary['seconds']:.1f}s"
    )
    for team, t in summary["teams"].items():
        wr = "-" if t["last_win_rate"] is None else f"{t['last_win_rate']:.2f}"
        ln = "-" if t["last_mean_ep_length"] is None else f"{t['last_mean_ep_length']:.1f}"
        out.print(
            f"  {team}: {t['versions']} versions, last round win rate {wr}, "
            f"mean episode length {ln}",
            highlight=False,
        )


@app.command(context_settings={"ignore_unknown_options": True})
def run(
    overrides: list[str] | None = typer.Argument(
        None, help="key=value settings, e.g. env=arena rounds=10"
    ),
    config: Path | None = typer.Option(None, "--config", "-c", help="YAML or TOML config file"),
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
        err.print(
            f"interrupted: the run keeps every completed phase; continue it with "
            f"spwrap resume {where}",
            markup=False,
            highlight=False,
            soft_wrap=True,
        )
        raise typer.Exit(130) from None
    _print_summary(summary)


@app.command()
def resume(
    run_dir: Path = typer.Argument(..., help="the run directory"),
    overrides: list[str] | None = typer.Argument(None, help="rounds=N to train further"),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress display"),
) -> None:
    """Continue an interrupted run from its last complete phase."""
    reporter = None if quiet else RichReporter(err)
    try:
        summary = api.resume(run_dir, overrides or [], reporter=reporter)
    except SpwrapError as exc:
        _fail(exc)
    except KeyboardInterrupt:
        err.print(
            f"interrupted: the run keeps every completed phase; continue it with "
            f"spwrap resume {run_dir}",
            markup=False,
            highlight=False,
            soft_wrap=True,
        )
        raise typer.Exit(130) from None
    _print_summary(summary)


# --- sweeps ------------------------------------------------------------------------------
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


@app.command(context_settings={"ignore_unknown_options": True})
def sweep(
    overrides: list[str] | None = typer.Argument(
        None,
        help="KEY=V1,V2 (a grid axis), KEY=VALUE (every run), and the sweep's own "
        "sweep_dir=DIR executor=local|ray max_parallel=N threads=1 crosstest=true "
        "ray.address=auto ray.num_cpus_per_run=1",
    ),
    config: Path | None = typer.Option(
        None, "--config", "-c", help="a sweep file (base: and grid:) or a run config file"
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="one line per run as it ends"),
) -> None:
    """Train a grid of runs, in parallel; run it again to continue it."""
    display = SweepProgress(err, quiet)
    try:
        res = api.sweep(
            overrides or [], config, display=display, progress=display.crosstest_progress
        )
    except SpwrapError as exc:
        _fail(exc)
    except KeyboardInterrupt:
        where = display.sweep_dir or "SWEEP"
        err.print(
            f"interrupted: every run keeps its committed phases; continue the sweep "
            f"with spwrap sweep sweep_dir={where}",
            markup=False,
            highlight=False,
            soft_wrap=True,
        )
        raise typer.Exit(130) from None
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
        self.progress = (
            None
            if quiet
            else Progress(
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                console=console,
                transient=True,
            )
        )
        self.task: Any = None

    def __enter__(self) -> Any:
        if self.progress is None:
            return None
        self.progress.start()

        progress = self.progress

        def update(done: int, total: int) -> None:
            if self.task is None:
                self.task = progress.add_task("episodes", total=total)
            progress.update(self.task, completed=done, total=total)

        return update

    def __exit__(self, *exc: Any) -> None:
        if self.progress is not None:
            self.progress.stop()


@contextmanager
def _notices() -> Iterator[None]:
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
        notices = dict.fromkeys(str(w.message) for w in seen if w.category is IdenticalEpisodes)
        for w in seen:
            if w.category is not IdenticalEpisodes:
                warnings.showwarning(w.message, w.category, w.filename, w.lineno)
        for msg in notices:
            err.print(f"warning: {msg}", markup=False, highlight=False, soft_wrap=True)


def _runs_and_options(args: list[str]) -> tuple[list[str], list[str]]:
    from spwrap.evaluation.options import split_runs_and_options

    return split_runs_and_options(args)


@app.command()
def tournament(
    run_dir: Path = typer.Argument(..., help="the run directory"),
    options: list[str] | None = typer.Argument(
        None,
        help="every=3 episodes=3 seed=0 deterministic=true metric=win|length n_envs=64 "
        "env.KEY=VALUE (evaluation overrides of the env's parameters; default "
        "env.randomize=true where the pack has it) "
        "executor=local|ray max_parallel=N ray.address=auto (play on workers)",
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress display"),
) -> None:
    """Master tournament: every k-th version of each team against the other team's."""
    from spwrap.evaluation.tournament import rich_table

    try:
        with _notices(), EpisodeProgress(err, quiet) as progress:
            res = api.tournament(run_dir, options or [], progress=progress)
    except SpwrapError as exc:
        _fail(exc)
    for m in res.matrices:
        out.print(rich_table(m))
        score = "-" if m.progress != m.progress else f"{m.progress:.3f}"
        out.print(
            f"progress score {m.teams[0]} vs {m.teams[1]}: {score} (share of cells won "
            f"by the version trained later; ideal 1)",
            highlight=False,
        )
    out.print(
        f"{res.played} episodes played, {res.cached} from the cache; matrix: "
        f"{res.run_dir / 'evaluation' / 'tournament.json'}",
        markup=False,
        highlight=False,
    )
    for f in res.figures:
        out.print(f"heatmap: {f}", markup=False, highlight=False)


@app.command()
def gauntlet(
    run_dir: Path = typer.Argument(..., help="the run directory"),
    options: list[str] | None = typer.Argument(
        None,
        help="every=1 episodes=20 references=random,bots (or bot names) seed=0 "
        "deterministic=true metric=win|length n_envs=64 env.KEY=VALUE "
        "executor=local|ray max_parallel=N ray.address=auto",
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress display"),
) -> None:
    """Every version of every team against fixed references: a random policy and the
    pack's scripted bots (shows forgetting and cycling a tournament hides)."""
    from spwrap.evaluation.gauntlet import rich_tables

    try:
        with _notices(), EpisodeProgress(err, quiet) as progress:
            res = api.gauntlet(run_dir, options or [], progress=progress)
    except SpwrapError as exc:
        _fail(exc)
    for table in rich_tables(res):
        out.print(table)
    out.print(
        f"{res.played} episodes played, {res.cached} from the cache; curves: "
        f"{res.run_dir / 'evaluation' / 'gauntlet.json'}",
        markup=False,
        highlight=False,
    )
    for f in res.figures:
        out.print(f"curve: {f}", markup=False, highlight=False)


@app.command()
def crosstest(
    args: list[str] = typer.Argument(
        ...,
        help="two or more run directories, then episodes=3 search_radius=3 seed=0 "
        "deterministic=true metric=win|length env.KEY=VALUE executor=local|ray "
        "max_parallel=N ray.address=auto",
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress display"),
) -> None:
    """Best version of each team of each run against the others: gains and a ranking."""
    from spwrap.evaluation.crosstest import rich_tables

    runs, options = _runs_and_options(args)
    try:
        with _notices(), EpisodeProgress(err, quiet) as progress:
            res = api.crosstest(runs, options, progress=progress)
    except SpwrapError as exc:
        _fail(exc)
    for table in rich_tables(res):
        out.print(table)
    out.print(
        f"{res.played} episodes played, {res.cached} from the cache; saved: "
        f"{res.runs[0] / 'evaluation' / 'crosstest.json'}",
        markup=False,
        highlight=False,
    )


@app.command()
def report(
    args: list[str] = typer.Argument(
        ...,
        help="one or more run directories, or one sweep directory, then "
        "tournament/crosstest options and out=FOLDER",
    ),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress display"),
) -> None:
    """Write a self-contained HTML report and a Markdown summary of runs or of a sweep
    (grouped crosstest with 95% intervals over seeds, curves and progress per group)."""
    runs, options = _runs_and_options(args)
    try:
        with _notices(), EpisodeProgress(err, quiet) as progress:
            res = api.report(runs, options, progress=progress)
    except SpwrapError as exc:
        _fail(exc)
    out.print(f"report: {res.html}", markup=False, highlight=False)
    out.print(f"summary: {res.markdown}", markup=False, highlight=False)
    out.print(f"{len(res.figures)} figures, {res.played} episodes played")


@app.command()
def play(
    run_dir: Path = typer.Argument(..., help="the run directory"),
    options: list[str] | None = typer.Argument(
        None,
        help="env.KEY=VALUE: evaluation overrides of the env's parameters (default: "
        "env.randomize=true where the pack has it)",
    ),
    gif: Path | None = typer.Option(None, "--gif", help="write the episode as a GIF (.gif)"),
    trajectory: Path | None = typer.Option(
        None, "--trajectory", help="write a trajectory plot (.png, .pdf or .svg)"
    ),
    version: list[str] | None = typer.Option(
        None,
        "--version",
        "-v",
        help="TEAM=VERSION: a version id, an index in training "
        "order (-1 latest) or latest; repeat per team",
    ),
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
                raise ConfigError(
                    f"--version expects TEAM=VERSION (e.g. prey=3 or predator=latest), got {item!r}"
                )
            versions[team] = ref
        from spwrap.evaluation.options import PlayOptions, parse_options

        env = parse_options(options or [], PlayOptions, "play").env
        rec = api.play(
            run_dir,
            versions,
            gif=gif,
            trajectory=trajectory,
            seed=seed,
            deterministic=not stochastic,
            fps=fps,
            env=env,
        )
    except SpwrapError as exc:
        _fail(exc)
    players = ", ".join(f"{t}={p.version}" for t, p in rec.players.items())
    out.print(
        f"{players}: winner {rec.winner or 'none (draw)'} after {rec.length} steps",
        markup=False,
        highlight=False,
    )
    if rec.gif is not None:
        out.print(f"gif: {rec.gif} ({len(rec.frames)} frames)", markup=False, highlight=False)
    if rec.trajectory_plot is not None:
        out.print(f"trajectory: {rec.trajectory_plot}", markup=False, highlight=False)


@app.command()
def export(
    run_dir: Path = typer.Argument(..., help="the run directory"),
    options: list[str] | None = typer.Argument(
        None,
        help="team=TEAM (default: every team) version=latest|INDEX|ID "
        "out=FILE.onnx (default: RUN/export/VERSION.onnx)",
    ),
) -> None:
    """Write a version's deterministic policy as an ONNX model (needs spwrap[onnx])."""
    try:
        models = api.export(run_dir, options or [])
    except SpwrapError as exc:
        _fail(exc)
    for m in models:
        out.print(
            f"{m.team} {m.version}: {m.path} ({m.size / 1024:.1f} KiB; obs -> {m.output})",
            markup=False,
            highlight=False,
            soft_wrap=True,
        )


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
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
        err.print(f"error: {msg} (see {cmd} --help)", markup=False, highlight=False, soft_wrap=True)
        sys.exit(1)
    except typer.Abort:
        sys.exit(130)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
