"""The Python API behind every CLI command: ``spwrap.api.run(...)`` is ``spwrap run ...``.

Example:
    >>> from spwrap import api
    >>> summary = api.run(["env=toy", "rounds=1", "steps_per_round=64",
    ...                    "run_dir=/tmp/toy-run"])  # doctest: +SKIP

    An env defined in Python, trained by the same trainer (no entry point needed):

    >>> summary = api.run(["rounds=3", "run_dir=runs/mine"],
    ...                   env_fn=partial(simple_tag_v4.parallel_env, continuous_actions=True),
    ...                   teams={"predator": "adversary_*", "prey": "agent_*"})  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from spwrap.config.schema import ResolvedConfig, default_tree, load_config, resolve, user_sources
from spwrap.config.tree import as_overrides, merge, normalize
from spwrap.env.envref import record, supplied, with_factory
from spwrap.errors import ConfigError
from spwrap.plugins.registry import Registry, get_registry
from spwrap.training import launch
from spwrap.training.progress import api_reporter
from spwrap.training.schedule import uses_workers

if TYPE_CHECKING:  # the trainer imports torch: load it only when training starts
    from spwrap.training.trainer import Reporter


def run(
    overrides: Sequence[str] | Mapping[str, Any] | ResolvedConfig = (),
    config_file: str | Path | None = None,
    reporter: Reporter | None = None,
    registry: Registry | None = None,
    env_fn: Callable[..., Any] | None = None,
    teams: Mapping[str, str | Sequence[str]] | None = None,
    verbose: int = 0,
    progress_bar: bool = False,
    **options: Any,
) -> dict[str, Any]:
    """Start a self-play run and train it to the end; return its summary.

    Args:
        overrides: ``key=value`` strings, or a mapping of the same keys (nested or dotted:
            ``{"algo": {"name": "ppo", "learning_rate": 3e-4}}``), or an already resolved
            config.
        config_file: a YAML or TOML file read before the overrides.
        reporter: progress display of your own (a
            :class:`~spwrap.training.trainer.Reporter`); overrides ``verbose`` and
            ``progress_bar``.
        registry: plugins to use (the process-wide registry by default).
        verbose: as SB3's ``verbose``: 0 (the default) prints nothing, 1 prints one line
            per finished phase (round, team, win rate, reward, episode length, online Elo),
            as ``spwrap run`` does.
        progress_bar: as SB3's ``learn(progress_bar=True)``: a progress bar of the run's
            env steps, with the time left.
        env_fn: an env factory of your own instead of ``env=``: any callable that returns a
            new PettingZoo ``ParallelEnv`` (a lambda, a function of your script,
            ``functools.partial``, a class); it makes every env of the run in this process.
            The run records it as ``env=pettingzoo env.module=MODULE:NAME env.kwargs=...``
            when it has a name another process can import (:mod:`spwrap.env.envref` says
            which), so ``spwrap resume``, ``tournament``, ``report`` and ``play`` rebuild it;
            else ``env.unnamed`` says why, and those need ``env_fn=`` again.
        teams: team -> agent ids or glob patterns (``teams.<team>=`` of the config),
            needed with ``env_fn``; their order is the order the teams train in.
        **options: config keys as keyword arguments (``rounds=20``, ``algo="sac"``,
            ``algo={"name": "ppo", "n_epochs": 5}``), over ``overrides``; checked as
            ``key=value`` arguments are, with the same one-line errors.

    Example:
        >>> api.run(env="toy", rounds=1, steps_per_round=64,
        ...         algo={"name": "ppo", "learning_rate": 3e-4})  # doctest: +SKIP
    """
    reporter = reporter or api_reporter(verbose, progress_bar)
    if isinstance(overrides, ResolvedConfig):
        if env_fn is not None or teams is not None or options:
            raise ConfigError(
                "give env_fn, teams and config keys with key=value overrides, not a resolved config"
            )
        return launch.train(overrides, reporter)
    args = as_overrides(overrides, options)
    if env_fn is not None or teams is not None:
        cfg = _load_with_env(args, config_file, registry, env_fn, teams)
    else:
        cfg = load_config(args, config_file, registry)
    unnamed = getattr(cfg.env.params, "unnamed", "") if env_fn is not None else ""
    if unnamed and uses_workers(cfg.raw, cfg.population_size):
        raise ConfigError(
            f"executor={cfg.raw.executor}: the learners train in other processes, which "
            f"cannot rebuild this env_fn ({unnamed}); train with executor=null, or give "
            f"env_fn a name they can import (a function of a module of your own)"
        )
    with supplied([cfg.run_dir], env_fn):  # what the run opens itself (its evaluations)
        return launch.train(with_factory(cfg, env_fn), reporter)


def _load_with_env(
    overrides: Sequence[str],
    config_file: str | Path | None,
    registry: Registry | None,
    env_fn: Callable[..., Any] | None,
    teams: Mapping[str, str | Sequence[str]] | None,
) -> ResolvedConfig:
    """The config of :func:`run` with ``env_fn`` and ``teams`` under the file and the
    overrides (which may not name another env)."""
    lib: dict[str, Any] = {}
    if env_fn is not None:
        lib["env"] = record(env_fn).config()
    if teams is not None:
        if not teams:
            raise ConfigError("teams needs at least two teams: {team: agent patterns}")
        lib["teams"] = {
            t: {"agents": [p] if isinstance(p, str) else list(p)} for t, p in teams.items()
        }
    sources: list[tuple[str, Any]] = [("env_fn and teams", normalize(lib))]
    tree = merge(default_tree(), sources[0][1])
    later: dict[str, Any] = {}
    for source in user_sources(config_file, overrides):
        later = merge(later, source[1])
        sources.append(source)
    if env_fn is not None and "env" in later:
        raise ConfigError(
            "env_fn and env= both name the env: give one (env_fn records itself as "
            "env=pettingzoo env.module=MODULE:NAME)"
        )
    tree = merge(tree, later)
    return resolve(tree, registry or get_registry(), sources)


def load_run_config(
    run_dir: str | Path, overrides: Sequence[str] = (), registry: Registry | None = None
) -> ResolvedConfig:
    """The resolved config of an existing run (from ``RUN/config.yaml``)."""
    return launch.load_run_config(run_dir, overrides, registry)


def resume(
    run_dir: str | Path,
    overrides: Sequence[str] | Mapping[str, Any] = (),
    reporter: Reporter | None = None,
    registry: Registry | None = None,
    env_fn: Callable[..., Any] | None = None,
    verbose: int = 0,
    progress_bar: bool = False,
    **options: Any,
) -> dict[str, Any]:
    """Continue an interrupted run after its last complete phase; return its summary.

    ``overrides`` (``key=value`` strings, a mapping or keyword arguments) may raise
    ``rounds`` to train an ended run further. ``env_fn`` makes the run's envs (needed when
    the run recorded no env reference: ``env.unnamed`` in its ``config.yaml``); ``verbose``
    and ``progress_bar`` are :func:`run`'s.
    """
    with supplied([run_dir], env_fn):
        return launch.resume(
            run_dir,
            as_overrides(overrides, options),
            reporter or api_reporter(verbose, progress_bar),
            registry,
        )


def sweep(
    args: Sequence[str] | Mapping[str, Any] = (),
    config_file: str | Path | None = None,
    display: Any = None,
    registry: Registry | None = None,
    progress: Any = None,
    **options: Any,
) -> Any:
    """Train a grid of runs, or continue one (``spwrap sweep env=arena seed=0,1,2``).

    Every run is a normal run directory under the sweep's folder; finished runs are skipped,
    interrupted ones resumed. A failed run does not raise: it is in the result's ``failed``.
    See :func:`spwrap.sweep.driver.run_sweep` and ``docs/scale.md``. ``args`` may be a
    mapping and keys may be keyword arguments; ``grid={"seed": [0, 1, 2]}`` gives the axes
    (as a sweep file's ``grid:`` does; ``seed=0,1,2`` as a string is one too).

    Example:
        >>> res = sweep(env="toy", rounds=2, grid={"seed": [0, 1]}, sweep_dir="/tmp/s")  # doctest: +SKIP
        >>> [(r.name, r.status) for r in res.rows]  # doctest: +SKIP
    """
    from spwrap.sweep import driver as sweeps
    from spwrap.sweep.plan import as_sweep_args

    return sweeps.sweep(as_sweep_args(args, options), config_file, display, registry, progress)


def plugins(registry: Registry | None = None) -> dict[str, list[dict[str, str]]]:
    """Every registered sampler, backend and env pack with its package and version."""
    return (registry or get_registry()).as_json()


Options = Sequence[str] | Mapping[str, Any]


def _options(options: Options, keywords: Mapping[str, Any]) -> Options:
    """An evaluation command's options with its keyword arguments over them."""
    if not keywords:
        return options
    if isinstance(options, Mapping):
        return {**options, **keywords}
    return as_overrides(options, keywords)


# --- evaluation (spwrap.evaluation; imported on use: matplotlib loads only when needed) ----
# ``env_fn``: makes the envs of a run that recorded no env reference (``env.unnamed`` in its
# config.yaml: its factory was a lambda or a function of a script run by path).
def tournament(
    run_dir: str | Path,
    options: Options = (),
    registry: Registry | None = None,
    progress: Any = None,
    env_fn: Callable[..., Any] | None = None,
    **keywords: Any,
) -> Any:
    """The master tournament of a run (``spwrap tournament RUN every=3 episodes=3``);
    options as ``key=value`` strings, a mapping or keyword arguments (``every=3``).

    See :func:`spwrap.evaluation.commands.tournament`.
    """
    from spwrap.evaluation import commands

    with supplied([run_dir], env_fn):
        return commands.tournament(run_dir, _options(options, keywords), registry, progress)


def crosstest(
    run_dirs: Sequence[str | Path],
    options: Options = (),
    registry: Registry | None = None,
    progress: Any = None,
    env_fn: Callable[..., Any] | None = None,
    **keywords: Any,
) -> Any:
    """Best versions of several runs against each other (``spwrap crosstest RUN_1 RUN_2``);
    ``env_fn`` makes the env of every run that needs one.

    See :func:`spwrap.evaluation.commands.crosstest`.
    """
    from spwrap.evaluation import commands

    with supplied(run_dirs, env_fn):
        return commands.crosstest(run_dirs, _options(options, keywords), registry, progress)


def report(
    run_dirs: Sequence[str | Path],
    options: Options = (),
    registry: Registry | None = None,
    progress: Any = None,
    env_fn: Callable[..., Any] | None = None,
    **keywords: Any,
) -> Any:
    """The HTML and Markdown report of one or several runs (``spwrap report RUN...``).

    See :func:`spwrap.evaluation.commands.report`.
    """
    from spwrap.evaluation import commands

    with supplied(run_dirs, env_fn):
        return commands.report(run_dirs, _options(options, keywords), registry, progress)


def gauntlet(
    run_dir: str | Path,
    options: Options = (),
    registry: Registry | None = None,
    progress: Any = None,
    env_fn: Callable[..., Any] | None = None,
    **keywords: Any,
) -> Any:
    """Every version of every team against fixed references (``spwrap gauntlet RUN``).

    See :func:`spwrap.evaluation.commands.gauntlet`.
    """
    from spwrap.evaluation import commands

    with supplied([run_dir], env_fn):
        return commands.gauntlet(run_dir, _options(options, keywords), registry, progress)


def play(
    run_dir: str | Path,
    versions: dict[str, str | int] | None = None,
    gif: str | Path | None = None,
    trajectory: str | Path | None = None,
    seed: int = 0,
    deterministic: bool = True,
    fps: float = 10.0,
    registry: Registry | None = None,
    env: dict[str, Any] | None = None,
    env_fn: Callable[..., Any] | None = None,
    frame_stride: int = 1,
    progress: Any = None,
) -> Any:
    """Play one episode of a run, as a GIF and a trajectory plot (``spwrap play RUN --gif``);
    ``env`` overrides the run's env parameters as ``env.KEY=VALUE`` does on the command line;
    ``env_fn`` makes the env (a GIF needs it to take ``render_mode``); ``frame_stride=N``
    keeps every N-th frame (``--every N``).

    See :func:`spwrap.evaluation.commands.play`.
    """
    from spwrap.evaluation import commands

    with supplied([run_dir], env_fn):
        return commands.play(
            run_dir,
            versions,
            gif,
            trajectory,
            seed,
            deterministic,
            fps,
            registry,
            env,
            frame_stride=frame_stride,
            progress=progress,
        )


def export(
    run_dir: str | Path,
    options: Options = (),
    registry: Registry | None = None,
    env_fn: Callable[..., Any] | None = None,
    **keywords: Any,
) -> Any:
    """A version's deterministic policy as an ONNX model (``spwrap export RUN team=prey``);
    needs the ``onnx`` extra. Returns the written :class:`~spwrap.policies.export.ExportedModel` list.

    See :func:`spwrap.policies.export.export`.
    """
    from spwrap.policies import export as onnx_export

    with supplied([run_dir], env_fn):
        return onnx_export.export(run_dir, _options(options, keywords), registry)
