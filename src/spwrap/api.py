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

from spwrap.config.schema import ResolvedConfig, load_config, resolve
from spwrap.config.tree import load_file, merge, normalize, parse_overrides
from spwrap.errors import ConfigError
from spwrap.plugins.registry import Registry, get_registry
from spwrap.training import launch
from spwrap.training.progress import api_reporter

if TYPE_CHECKING:  # the trainer imports torch: load it only when training starts
    from spwrap.training.trainer import Reporter


def run(
    overrides: Sequence[str] | ResolvedConfig = (),
    config_file: str | Path | None = None,
    reporter: Reporter | None = None,
    registry: Registry | None = None,
    env_fn: Callable[..., Any] | None = None,
    teams: Mapping[str, str | Sequence[str]] | None = None,
    verbose: int = 0,
    progress_bar: bool = False,
) -> dict[str, Any]:
    """Start a self-play run and train it to the end; return its summary.

    Args:
        overrides: ``key=value`` strings (or an already resolved config).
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
        env_fn: an env factory of your own instead of ``env=``: a module-level function
            named ``parallel_env`` or ``env``, a ``ParallelEnv`` subclass, or
            ``functools.partial`` of one with keyword arguments. The run records it as
            ``env=pettingzoo env.module=MODULE:NAME env.kwargs=...`` (see
            :mod:`spwrap.env.envref`), so ``spwrap resume``, ``tournament``, ``report`` and
            ``play`` rebuild it by name.
        teams: team -> agent ids or glob patterns (``teams.<team>=`` of the config),
            needed with ``env_fn``; their order is the order the teams train in.
    """
    reporter = reporter or api_reporter(verbose, progress_bar)
    if env_fn is not None or teams is not None:
        if isinstance(overrides, ResolvedConfig):
            raise ConfigError(
                "give env_fn and teams with key=value overrides, not a resolved config"
            )
        cfg = _load_with_env(overrides, config_file, registry, env_fn, teams)
    elif isinstance(overrides, ResolvedConfig):
        cfg = overrides
    else:
        cfg = load_config(overrides, config_file, registry)
    return launch.train(cfg, reporter)


def _load_with_env(
    overrides: Sequence[str],
    config_file: str | Path | None,
    registry: Registry | None,
    env_fn: Callable[..., Any] | None,
    teams: Mapping[str, str | Sequence[str]] | None,
) -> ResolvedConfig:
    """The config of :func:`run` with ``env_fn`` and ``teams`` under the file and the
    overrides (which may not name another env)."""
    from spwrap.env.envref import env_ref

    lib: dict[str, Any] = {}
    if env_fn is not None:
        lib["env"] = env_ref(env_fn).config()
    if teams is not None:
        if not teams:
            raise ConfigError("teams needs at least two teams: {team: agent patterns}")
        lib["teams"] = {
            t: {"agents": [p] if isinstance(p, str) else list(p)} for t, p in teams.items()
        }
    tree: dict[str, Any] = {"sampler": {"name": "uniform"}, "algo": {"name": "ppo"}}
    sources: list[tuple[str, Any]] = [("env_fn and teams", normalize(lib))]
    tree = merge(tree, sources[0][1])
    later: dict[str, Any] = {}
    if config_file is not None:
        from_file = load_file(config_file)
        later = merge(later, from_file)
        sources.append((f"config file {config_file}", from_file))
    from_args = parse_overrides(overrides)
    later = merge(later, from_args)
    sources.append(("the overrides", from_args))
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
    overrides: Sequence[str] = (),
    reporter: Reporter | None = None,
    registry: Registry | None = None,
    verbose: int = 0,
    progress_bar: bool = False,
) -> dict[str, Any]:
    """Continue an interrupted run after its last complete phase; return its summary.

    ``overrides`` may raise ``rounds`` to train an ended run further; ``verbose`` and
    ``progress_bar`` are :func:`run`'s.
    """
    return launch.resume(
        run_dir, overrides, reporter or api_reporter(verbose, progress_bar), registry
    )


def sweep(
    args: Sequence[str] = (),
    config_file: str | Path | None = None,
    display: Any = None,
    registry: Registry | None = None,
    progress: Any = None,
) -> Any:
    """Train a grid of runs, or continue one (``spwrap sweep env=arena seed=0,1,2``).

    Every run is a normal run directory under the sweep's folder; finished runs are skipped,
    interrupted ones resumed. A failed run does not raise: it is in the result's ``failed``.
    See :func:`spwrap.sweep.driver.run_sweep` and ``docs/scale.md``.

    Example:
        >>> res = sweep(["env=toy", "seed=0,1", "rounds=2", "sweep_dir=/tmp/s"])  # doctest: +SKIP
        >>> [(r.name, r.status) for r in res.rows]  # doctest: +SKIP
    """
    from spwrap.sweep import driver as sweeps

    return sweeps.sweep(args, config_file, display, registry, progress)


def plugins(registry: Registry | None = None) -> dict[str, list[dict[str, str]]]:
    """Every registered sampler, backend and env pack with its package and version."""
    return (registry or get_registry()).as_json()


# --- evaluation (spwrap.evaluation; imported on use: matplotlib loads only when needed) ----
def tournament(
    run_dir: str | Path,
    options: Sequence[str] | dict[str, Any] = (),
    registry: Registry | None = None,
    progress: Any = None,
) -> Any:
    """The master tournament of a run (``spwrap tournament RUN every=3 episodes=3``).

    See :func:`spwrap.evaluation.commands.tournament`.
    """
    from spwrap.evaluation import commands

    return commands.tournament(run_dir, options, registry, progress)


def crosstest(
    run_dirs: Sequence[str | Path],
    options: Sequence[str] | dict[str, Any] = (),
    registry: Registry | None = None,
    progress: Any = None,
) -> Any:
    """Best versions of several runs against each other (``spwrap crosstest RUN_1 RUN_2``).

    See :func:`spwrap.evaluation.commands.crosstest`.
    """
    from spwrap.evaluation import commands

    return commands.crosstest(run_dirs, options, registry, progress)


def report(
    run_dirs: Sequence[str | Path],
    options: Sequence[str] | dict[str, Any] = (),
    registry: Registry | None = None,
    progress: Any = None,
) -> Any:
    """The HTML and Markdown report of one or several runs (``spwrap report RUN...``).

    See :func:`spwrap.evaluation.commands.report`.
    """
    from spwrap.evaluation import commands

    return commands.report(run_dirs, options, registry, progress)


def gauntlet(
    run_dir: str | Path,
    options: Sequence[str] | dict[str, Any] = (),
    registry: Registry | None = None,
    progress: Any = None,
) -> Any:
    """Every version of every team against fixed references (``spwrap gauntlet RUN``).

    See :func:`spwrap.evaluation.commands.gauntlet`.
    """
    from spwrap.evaluation import commands

    return commands.gauntlet(run_dir, options, registry, progress)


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
    frame_stride: int = 1,
    progress: Any = None,
) -> Any:
    """Play one episode of a run, as a GIF and a trajectory plot (``spwrap play RUN --gif``);
    ``env`` overrides the run's env parameters as ``env.KEY=VALUE`` does on the command line;
    ``frame_stride=N`` keeps every N-th frame (``--every N``).

    See :func:`spwrap.evaluation.commands.play`.
    """
    from spwrap.evaluation import commands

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
    options: Sequence[str] | dict[str, Any] = (),
    registry: Registry | None = None,
) -> Any:
    """A version's deterministic policy as an ONNX model (``spwrap export RUN team=prey``);
    needs the ``onnx`` extra. Returns the written :class:`~spwrap.policies.export.ExportedModel` list.

    See :func:`spwrap.policies.export.export`.
    """
    from spwrap.policies import export as onnx_export

    return onnx_export.export(run_dir, options, registry)
