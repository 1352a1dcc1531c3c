"""What ``spwrap tournament|crosstest|report|play`` run: each a plain function over a run
directory and ``key=value`` options (the thin layer under :mod:`spwrap.api`)."""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

from spwrap.config.schema import MAX_SEED
from spwrap.errors import ConfigError, cut, reading_runs
from spwrap.evaluation.engine.evalrun import EvalRun
from spwrap.evaluation.engine.workers import playing_as
from spwrap.evaluation.options import (
    CrosstestOptions,
    GauntletOptions,
    ReportOptions,
    TournamentOptions,
    parse_options,
)
from spwrap.trust import check_out_folder

Progress = Callable[[int, int], None]
Options = Sequence[str] | Mapping[str, Any]

__all__ = ["crosstest", "gauntlet", "play", "report", "tournament"]


def _open(
    stack: ExitStack, run_dir: str | Path, registry: Any, env: Mapping[str, Any] | None
) -> EvalRun:
    """``run_dir`` opened for evaluation (with env ``env`` overrides and the evaluation
    defaults), closed with ``stack``; a run with a team that has no version is refused."""
    return stack.enter_context(EvalRun(run_dir, registry, env, defaults=True)).require_versions()


@contextmanager
def _measuring(run_dir: str | Path, opts: Any, registry: Any) -> Iterator[EvalRun]:
    """``run_dir`` opened for one measure of it (``opts.env`` overrides, the evaluation
    defaults; a team without a version refused), its matches on the workers ``opts`` names."""
    with (
        reading_runs([run_dir]),
        EvalRun(run_dir, registry, opts.env, defaults=True) as run,
        playing_as(opts),
    ):
        yield run.require_versions()


def tournament(
    run_dir: str | Path,
    options: Options = (),
    registry: Any = None,
    progress: Progress | None = None,
) -> Any:
    """The master tournament of a run: matrices saved to ``RUN/evaluation/tournament.json``,
    heatmaps to ``RUN/figures/``. Returns a :class:`~.tournament.TournamentResult`.

    Args:
        run_dir: the run.
        options: ``every=3 episodes=3 seed=0 deterministic=true n_envs=64 metric=win``;
            ``executor=local|ray max_parallel=N ray.address=...`` play the matches on
            workers (the same results, stored in the same cache, by this process).
        registry: plugins (the process-wide registry by default; workers use theirs).
        progress: called with (episodes done, episodes to play).
    """
    from spwrap.evaluation.plots import tournament_heatmaps
    from spwrap.evaluation.tournament import run_tournament, save_tournament

    opts = parse_options(options, TournamentOptions, "tournament")
    with _measuring(run_dir, opts, registry) as run:
        res = run_tournament(run, opts, progress)
        save_tournament(res)
        res.figures = [p for m in res.matrices for p in tournament_heatmaps(m, run.dir / "figures")]
    return res


def gauntlet(
    run_dir: str | Path,
    options: Options = (),
    registry: Any = None,
    progress: Progress | None = None,
) -> Any:
    """Every version of every team against fixed references (a random policy, the pack's
    scripted bots): curves saved to ``RUN/evaluation/gauntlet.json``, figures to
    ``RUN/figures/gauntlet_<team>.png``. Returns a :class:`~.gauntlet.GauntletResult`.

    Args:
        run_dir: the run.
        options: ``every=1 episodes=20 references=random,bots seed=0 deterministic=true
            n_envs=64 env.KEY=VALUE``; ``executor=local|ray ...`` as for :func:`tournament`.
        registry: plugins (the process-wide registry by default).
        progress: called with (episodes done, episodes to play).
    """
    from spwrap.evaluation.gauntlet import run_gauntlet, save_gauntlet
    from spwrap.evaluation.plots import gauntlet_plots

    opts = parse_options(options, GauntletOptions, "gauntlet")
    with _measuring(run_dir, opts, registry) as run:
        res = run_gauntlet(run, opts, progress)
        save_gauntlet(res)
        res.figures = gauntlet_plots(res.curves, run.dir / "figures")
    return res


def crosstest(
    run_dirs: Sequence[str | Path],
    options: Options = (),
    registry: Any = None,
    progress: Progress | None = None,
) -> Any:
    """Crosstest of several runs (saved to ``RUN_1/evaluation/crosstest.json``). Returns a
    :class:`~.crosstest.CrosstestResult`.

    Args:
        run_dirs: two or more runs trained on the same env.
        options: ``episodes=3 search_radius=3 seed=0 deterministic=true metric=win``;
            ``executor=local|ray max_parallel=N ray.address=...`` as for :func:`tournament`.
    """
    from spwrap.evaluation.crosstest import run_crosstest, save_crosstest

    opts = parse_options(options, CrosstestOptions, "crosstest")
    if len(run_dirs) < 2:
        raise ConfigError(
            f"crosstest needs at least two runs, got {len(run_dirs)}: "
            f"{', '.join(map(str, run_dirs)) or 'none'}"
        )
    with reading_runs(run_dirs), ExitStack() as stack:
        runs = [_open(stack, d, registry, opts.env) for d in run_dirs]
        stack.enter_context(playing_as(opts))
        res = run_crosstest(runs, opts, progress)
        save_crosstest(res, runs[0].dir)
    return res


def report(
    run_dirs: Sequence[str | Path],
    options: Options = (),
    registry: Any = None,
    progress: Progress | None = None,
) -> Any:
    """Write ``report.html`` (self-contained) and ``report.md`` for one or several runs, or
    for a sweep. Returns a :class:`~.report.ReportResult`.

    Args:
        run_dirs: one run, or several (adds the crosstest and curves over seeds), or one
            sweep directory (``SWEEP/sweep.yaml``: adds the grouped crosstest, curves and
            progress scores per group; also writes ``SWEEP/crosstest.json``).
        options: tournament and crosstest options, and ``out=FOLDER`` (default: the first run,
            or the sweep).
    """
    from spwrap.evaluation.report.runs import build_report, check_output_folder
    from spwrap.sweep.spec import is_sweep

    opts = parse_options(options, ReportOptions, "report")
    if not run_dirs:
        raise ConfigError("report needs at least one run directory")
    sweeps = [d for d in run_dirs if is_sweep(d)]
    if sweeps and len(run_dirs) > 1:
        raise ConfigError(
            f"report: {sweeps[0]} is a sweep; give a sweep alone (spwrap report "
            f"SWEEP), or run directories without one"
        )
    if opts.out:
        check_output_folder(opts.out, "report: out=")
    if sweeps:
        return _sweep_report(sweeps[0], opts, registry, progress)
    if opts.out:  # never into a run's data folders
        check_out_folder(opts.out, run_dirs, "report: out=")
    with reading_runs(run_dirs), ExitStack() as stack:
        runs = [_open(stack, d, registry, opts.env) for d in run_dirs]
        return build_report(runs, opts, progress)


def _sweep_report(
    sweep_dir: str | Path, opts: ReportOptions, registry: Any, progress: Progress | None
) -> Any:
    """The report of a sweep's finished runs (those left out are noted in it)."""
    from spwrap.evaluation.grouped import finished_runs, open_runs
    from spwrap.evaluation.report.sweep import build_sweep_report
    from spwrap.sweep.spec import load_sweep

    sweep = load_sweep(sweep_dir)
    if opts.out:  # never into a run's data folders
        check_out_folder(opts.out, [sweep.dir / r.name for r in sweep.runs], "report: out=")
    members, notes = finished_runs(sweep)
    with reading_runs([m.dir for m in members]), open_runs(members, registry, opts.env) as runs:
        return build_sweep_report(sweep, members, runs, opts, notes, progress)


def play(
    run_dir: str | Path,
    versions: Mapping[str, str | int] | None = None,
    gif: str | Path | None = None,
    trajectory: str | Path | None = None,
    seed: int = 0,
    deterministic: bool = True,
    fps: float = 10.0,
    registry: Any = None,
    env: Mapping[str, Any] | None = None,
    frame_stride: int = 1,
    progress: Any = None,
) -> Any:
    """Play one episode; write it as a GIF and its trajectories as a PNG if asked.

    Args:
        run_dir: the run.
        versions: team -> version id, index in training order (-1 latest) or ``"latest"``.
        gif: where to write the animated GIF (needs an env that renders ``rgb_array``).
        trajectory: where to write the trajectory plot (needs an env with ``trajectory``).
        seed: env reset seed.
        deterministic: policies act deterministically.
        fps: GIF frames per second.
        env: evaluation overrides of the env's parameters (``{"randomize": False}``); the
            evaluation defaults apply under them, as for :func:`tournament`.
        frame_stride: keep every N-th frame of the GIF (``spwrap play --every N``; the first
            and the last always); the other steps are not rendered. At the same ``fps`` the
            GIF plays N times faster.
        progress: ``progress(stage, done, total)`` of the steps played, then of the GIF's
            frames written (:data:`~.play.PlayProgress`).

    Returns:
        The :class:`~.play.EpisodeRecording`, with ``gif`` and ``trajectory_plot`` set to the
        files written (or None).
    """
    from spwrap.evaluation.play import (
        GIF_SUFFIXES,
        PLOT_SUFFIXES,
        RenderError,
        check_output_file,
        play_episode,
        save_gif,
    )
    from spwrap.evaluation.plots import trajectory_plot

    # Every argument is checked before the episode is played.
    if not math.isfinite(fps) or fps <= 0:
        raise ConfigError(f"--fps {fps}: must be a positive number of frames per second")
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        raise ConfigError(f"--seed {cut(seed)}: must be an integer from 0 to {MAX_SEED}")
    if isinstance(frame_stride, bool) or not isinstance(frame_stride, int) or frame_stride < 1:
        raise ConfigError(
            f"--every {frame_stride}: keep every N-th frame; give an integer >= 1 (1: all)"
        )
    if gif is not None:
        gif = check_output_file(gif, "--gif", GIF_SUFFIXES)
    if trajectory is not None:
        trajectory = check_output_file(trajectory, "--trajectory", PLOT_SUFFIXES)
        if gif is not None and Path(gif).absolute() == Path(trajectory).absolute():
            raise ConfigError(f"--gif and --trajectory name the same file {gif}")
    with reading_runs([run_dir]), EvalRun(run_dir, registry, env, defaults=True) as run:
        rec = play_episode(
            run,
            versions,
            seed=seed,
            deterministic=deterministic,
            render=gif is not None,
            frame_stride=frame_stride,
            progress=progress,
        )
        rec.trajectory_plot = None
        if trajectory is not None and rec.trajectory is None:
            raise RenderError(
                f"env {run.env.pack.name!r} exposes no trajectory of "
                f"positions; play without --trajectory"
            )
        rec.gif = save_gif(rec.frames, gif, fps=fps, progress=progress) if gif is not None else None
        if trajectory is not None:
            title = " vs ".join(p.version for p in rec.players.values())
            traj = rec.trajectory
            assert traj is not None  # checked above
            rec.trajectory_plot = _atomic_plot(
                lambda tmp: trajectory_plot(
                    traj, run.env.teams, tmp, rec.trajectory_dims, title, rec.trajectory_bounds
                ),
                Path(trajectory),
            )
    return rec


def _atomic_plot(draw: Callable[[Path], Path | None], path: Path) -> Path | None:
    """Draw a figure into a temporary file next to ``path`` (same suffix, so the same format),
    then rename it into place: a reader of ``path`` never sees half a file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
    try:
        if draw(tmp) is None:
            return None
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
