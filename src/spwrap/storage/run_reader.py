"""A run directory opened for reading: its config and its teams, checked, in one place.

Every command that reads an existing run (resume, tournament, crosstest, gauntlet, report,
play, export) starts here. :func:`read_run_tree` checks that a folder is a run and returns
its ``config.yaml`` as plain data, :func:`open_run_config` resolves it against the plugins,
and :func:`run_teams` resolves the team of every agent of the run's env. No module inside the
run is ever imported (:func:`~spwrap.trust.no_imports_from`).

Example:
    >>> cfg = open_run_config("runs/toy")  # doctest: +SKIP
    >>> run_teams(cfg)  # doctest: +SKIP
    {'predator': ['adversary_0'], 'prey': ['agent_0']}
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from spwrap.config.schema import ResolvedConfig, resolve
from spwrap.config.tree import load_file, merge
from spwrap.env.copies import make_pack_env
from spwrap.env.envref import apply_supplied
from spwrap.env.teams import TeamSpec
from spwrap.env.wrappers import WrapperSpec
from spwrap.errors import ConfigError, RunStateError, TeamSpecError, nearest
from spwrap.trust import check_run_files, no_imports_from

if TYPE_CHECKING:
    from spwrap.plugins.registry import Registry


def read_run_tree(run_dir: str | Path, need_db: bool = True) -> dict[str, Any]:
    """The ``config.yaml`` of the run in ``run_dir`` as plain data, with ``run_dir`` set.

    Args:
        run_dir: the run directory.
        need_db: a run must also hold ``run.db`` (every reader; a resume of a run killed
            before its first write may not).

    Raises:
        RunStateError: one line: the folder is missing, a file, not a run, or its config is
            unreadable.
    """
    run_dir = Path(run_dir)
    no_imports_from(run_dir)  # a module shipped inside the run is never imported
    path = run_dir / "config.yaml"
    if not run_dir.exists():
        raise RunStateError(f"run directory {run_dir} does not exist (make a run with spwrap run)")
    if not run_dir.is_dir():
        raise RunStateError(
            f"{run_dir} is a file, not a run directory (give the folder spwrap run printed)"
        )
    needed = ("config.yaml", "run.db") if need_db else ("config.yaml",)
    missing = [n for n in needed if not (run_dir / n).exists()]
    if missing:
        raise RunStateError(
            f"{run_dir} is not a spwrap run: it has no {' and no '.join(missing)}"
            f" (a run holds config.yaml and run.db; make one with spwrap run)"
        )
    check_run_files(run_dir)  # no link, no FIFO among the run's files: before any read
    if not path.is_file():
        raise RunStateError(
            f"{path} is not a file: the run's config must be the YAML file "
            f"spwrap run wrote; restore it"
        )
    try:
        tree = load_file(path)  # bounded: a regular file, its size, nesting and aliases
    except OSError as exc:
        raise RunStateError(f"cannot read {path}: {exc.strerror}") from None
    except ConfigError as exc:
        raise RunStateError(
            " ".join(
                f"the run's config is broken: {exc}; restore the YAML file spwrap run wrote".split()
            )
        ) from None
    tree["run_dir"] = str(run_dir)
    return tree


def open_run_config(
    run_dir: str | Path,
    registry: Registry | None = None,
    extra: Mapping[str, Any] | None = None,
    need_db: bool = True,
) -> ResolvedConfig:
    """The resolved config of the run in ``run_dir`` (``RUN/config.yaml``).

    Args:
        run_dir: the run directory.
        registry: plugins (the process-wide registry by default).
        extra: a nested tree merged over the file (a resume's allowed overrides).
        need_db: as for :func:`read_run_tree`.
    """
    tree = read_run_tree(run_dir, need_db)
    if extra:
        tree = merge(tree, dict(extra))
        tree["run_dir"] = str(run_dir)
    if registry is None:
        from spwrap.plugins.registry import get_registry

        registry = get_registry()
    return apply_supplied(resolve(tree, registry))  # an env_fn given to spwrap.api for it


def run_teams(
    cfg: ResolvedConfig, params: Any = None, wrappers: Sequence[WrapperSpec] = ()
) -> dict[str, list[str]]:
    """Team -> agent ids of the run's env (``teams.*.agents`` of the config, else the pack's
    team spec), in the order the spec resolves them (``team_order`` is the caller's: the
    trainer checks it, evaluation plays in it).

    Args:
        cfg: the run's resolved config.
        params: env parameters to make the env with (default: the run's).
        wrappers: the env's ``env.wrappers`` to make it in (the trainer's; default: none).

    Raises:
        TeamSpecError: a ``teams.<name>`` of the config names no team of the env.
    """
    pack, params = cfg.env.item, params if params is not None else cfg.env.params
    cfg_teams = {t: tc.agents for t, tc in cfg.raw.teams.items() if tc.agents}
    spec = TeamSpec(cfg_teams) if cfg_teams else pack.team_spec(params)
    env = make_pack_env(pack, params, None, wrappers)
    try:
        teams = spec.resolve(env.possible_agents)
    finally:
        env.close()
    for t in cfg.raw.teams:
        if t not in teams:
            raise TeamSpecError(f"teams.{t}: no such team; teams: " + ", ".join(nearest(t, teams)))
    return teams
