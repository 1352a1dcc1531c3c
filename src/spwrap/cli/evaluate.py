"""The evaluation commands of the ``spwrap`` command line (``tournament``, ``gauntlet``,
``crosstest``, ``report``, ``play``) and ``export``: thin Typer commands over
:mod:`spwrap.api`, registered on the app by :mod:`spwrap.cli.root`.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import typer

from spwrap import api
from spwrap.cli.console import (
    EpisodeProgress,
    Quiet,
    RunDir,
    StageProgress,
    err,
    fail,
    notices,
    out,
)
from spwrap.errors import ConfigError, SpwrapError


def _runs_and_options(args: list[str]) -> tuple[list[str], list[str]]:
    from spwrap.evaluation.options import split_runs_and_options

    return split_runs_and_options(args)


def _played(res: Any, saved: str) -> None:
    """The line every measure ends with: episodes played and cached, where it was saved."""
    out.print(
        f"{res.played} episodes played, {res.cached} from the cache; {saved}",
        markup=False,
        highlight=False,
    )


def _measure(quiet: bool, measure: Callable[[Any], Any]) -> Any:
    """``measure(progress)`` (an evaluation over episodes) with a bar of its episodes and
    evaluation's notices on stderr; a spwrap error ends the command as ``error: ...``."""
    try:
        with notices(), EpisodeProgress(err, quiet) as progress:
            return measure(progress)
    except SpwrapError as exc:
        fail(exc)


def _paths(what: str, paths: list[Path]) -> None:
    for f in paths:
        out.print(f"{what}: {f}", markup=False, highlight=False)


def tournament(
    run_dir: RunDir,
    options: list[str] | None = typer.Argument(
        None,
        help="every=3 episodes=3 seed=0 deterministic=true metric=win|length n_envs=64 "
        "env.KEY=VALUE (evaluation overrides of the env's parameters; default "
        "env.randomize=true where the pack has it) "
        "executor=local|ray max_parallel=N ray.address=auto (play on workers)",
    ),
    quiet: Quiet = False,
) -> None:
    """Master tournament: every k-th version of each team against the other team's."""
    from spwrap.evaluation.tournament import rich_table

    res = _measure(
        quiet, lambda progress: api.tournament(run_dir, options or [], progress=progress)
    )
    for m in res.matrices:
        out.print(rich_table(m))
        score = "-" if m.progress != m.progress else f"{m.progress:.3f}"
        out.print(
            f"progress score {m.teams[0]} vs {m.teams[1]}: {score} (share of cells won "
            f"by the version trained later; ideal 1)",
            highlight=False,
        )
    _played(res, f"matrix: {res.run_dir / 'evaluation' / 'tournament.json'}")
    _paths("heatmap", res.figures)


def gauntlet(
    run_dir: RunDir,
    options: list[str] | None = typer.Argument(
        None,
        help="every=1 episodes=20 references=random,bots (or bot names) seed=0 "
        "deterministic=true metric=win|length n_envs=64 env.KEY=VALUE "
        "executor=local|ray max_parallel=N ray.address=auto",
    ),
    quiet: Quiet = False,
) -> None:
    """Every version of every team against fixed references: a random policy and the
    pack's scripted bots (shows forgetting and cycling a tournament hides)."""
    from spwrap.evaluation.gauntlet import rich_tables

    res = _measure(quiet, lambda progress: api.gauntlet(run_dir, options or [], progress=progress))
    for table in rich_tables(res):
        out.print(table)
    _played(res, f"curves: {res.run_dir / 'evaluation' / 'gauntlet.json'}")
    _paths("curve", res.figures)


def crosstest(
    args: list[str] = typer.Argument(
        ...,
        help="two or more run directories, then episodes=3 search_radius=3 seed=0 "
        "deterministic=true metric=win|length env.KEY=VALUE executor=local|ray "
        "max_parallel=N ray.address=auto",
    ),
    quiet: Quiet = False,
) -> None:
    """Best version of each team of each run against the others: gains and a ranking."""
    from spwrap.evaluation.crosstest import rich_tables

    runs, options = _runs_and_options(args)
    res = _measure(quiet, lambda progress: api.crosstest(runs, options, progress=progress))
    for table in rich_tables(res):
        out.print(table)
    _played(res, f"saved: {res.runs[0] / 'evaluation' / 'crosstest.json'}")


def report(
    args: list[str] = typer.Argument(
        ...,
        help="one or more run directories, or one sweep directory, then "
        "tournament/crosstest options and out=FOLDER",
    ),
    quiet: Quiet = False,
) -> None:
    """Write a self-contained HTML report and a Markdown summary of runs or of a sweep
    (grouped crosstest with 95% intervals over seeds, curves and progress per group)."""
    runs, options = _runs_and_options(args)
    res = _measure(quiet, lambda progress: api.report(runs, options, progress=progress))
    out.print(f"report: {res.html}", markup=False, highlight=False)
    out.print(f"summary: {res.markdown}", markup=False, highlight=False)
    out.print(f"{len(res.figures)} figures, {res.played} episodes played")


def play(
    run_dir: RunDir,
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
    every: int = typer.Option(
        1,
        "--every",
        help="keep every N-th frame of the GIF (the first and the last always; the other "
        "steps are not rendered): a shorter GIF, made faster, that plays N times faster "
        "at the same --fps",
    ),
    quiet: Quiet = False,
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
        with StageProgress(err, quiet) as progress:
            rec = api.play(
                run_dir,
                versions,
                gif=gif,
                trajectory=trajectory,
                seed=seed,
                deterministic=not stochastic,
                fps=fps,
                env=env,
                frame_stride=every,
                progress=progress,
            )
    except SpwrapError as exc:
        fail(exc)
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


def export(
    run_dir: RunDir,
    options: list[str] | None = typer.Argument(
        None,
        help="team=TEAM (default: every team) version=latest|INDEX|ID "
        "out=FILE.onnx (default: RUN/export/VERSION.onnx)",
    ),
) -> None:
    """Write a version's deterministic policy as an ONNX model (needs spwrap\\[onnx])."""
    try:
        models = api.export(run_dir, options or [])
    except SpwrapError as exc:
        fail(exc)
    for m in models:
        out.print(
            f"{m.team} {m.version}: {m.path} ({m.size / 1024:.1f} KiB; obs -> {m.output})",
            markup=False,
            highlight=False,
            soft_wrap=True,
        )
