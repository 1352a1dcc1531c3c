"""The run directory of a :class:`~spwrap.wrapper.selfplay_wrapper.SelfPlayWrapper`: an ordinary run.

A wrapper's run has what ``spwrap run`` writes (``run.db`` with its schema and the run's
config in ``meta``, ``config.yaml``, ``archive/``, ``metrics.csv``) and one more ``meta`` key,
``made_by: SelfPlayWrapper``: it has no trainer phases, so ``spwrap resume`` refuses it and
``SelfPlayWrapper.open`` refuses a trainer's run. ``run.db`` appears by a rename once it holds
its schema and config and ``config.yaml`` is written, as in the trainer: a folder with a
``run.db`` is a whole run.

Its ``config.yaml`` holds only what the wrapper knows and uses (:data:`WRAPPER_KEYS`: the env,
the teams, the sampler, ``n_envs``, ``seed``, ...), none of the trainer's settings (rounds,
``steps_per_round``, ``algo``), which never applied to the user's own models: what each of
them was is recorded with each version (:mod:`spwrap.wrapper.models`). The run's online Elo
(``meta`` key :data:`ELO_KEY`) is the trainer's :class:`~spwrap.evaluation.ratings.elo.OnlineElo`.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from spwrap.config.schema import ResolvedConfig, resolve, run_identity
from spwrap.config.tree import dump_yaml, flatten, load_file
from spwrap.errors import RunStateError
from spwrap.storage.archive import atomic_write
from spwrap.storage.metrics import write_metrics as write_rows
from spwrap.storage.store import RunStore
from spwrap.trust import check_run_files, no_imports_from

#: ``run.db`` meta key that marks a run made by the wrapper (``spwrap run`` runs lack it).
ORIGIN_KEY = "made_by"
ORIGIN = "SelfPlayWrapper"
#: ``run.db`` meta key holding each team's pool state (sampler state, generator).
POOLS_KEY = "wrapper_pools"
#: ``run.db`` meta key holding the online Elo's state (``OnlineElo.state_dict``).
ELO_KEY = "wrapper_elo"
#: The keys of a wrapper run's ``config.yaml``: the settings a wrapper has and applies.
WRAPPER_KEYS = (
    "env",
    "teams",
    "team_order",
    "sampler",
    "n_envs",
    "switch",
    "seed",
    "deterministic_opponents",
    "opponent_cache",
    "elo_k",
    "check_finite",
    "run_dir",
)


def wrapper_config(cfg: ResolvedConfig) -> dict[str, Any]:
    """The config a wrapper's run records: :data:`WRAPPER_KEYS` of the resolved config, each
    team with its agents only (its ``algo`` is the user's model, not a setting)."""
    d = cfg.as_dict()
    out = {k: d[k] for k in WRAPPER_KEYS if k in d}
    out["teams"] = {t: {"agents": tc.get("agents")} for t, tc in d["teams"].items()}
    return out


def made_by(run_dir: Path) -> Any:
    """What made the run in ``run_dir`` (``"SelfPlayWrapper"``, or ``None`` for the
    trainer), read as evaluation commands read a run."""
    reader = RunStore.reader(run_dir / "run.db")  # a spwrap database, as readers see it
    try:
        return reader.meta(ORIGIN_KEY)
    finally:
        reader.close()


def create_store(cfg: ResolvedConfig) -> RunStore:
    """Write a new wrapper run's ``run.db`` and ``config.yaml`` (the caller holds the run
    lock and has checked that ``run_dir`` holds no run); return the open store."""
    d = Path(cfg.run_dir)
    if (d / "run.db").exists():  # another process made it between the check and the lock
        raise RunStateError(f"run directory {d} already holds a run")
    new = d / ".run.db.new"
    for leftover in (new, d / ".run.db.new-wal", d / ".run.db.new-shm"):
        leftover.unlink(missing_ok=True)
    recorded = wrapper_config(cfg)
    store = RunStore(new)
    identity = run_identity(cfg)  # what resume may change and run_dir left out, as the trainer
    store.set_meta("config", {k: v for k, v in recorded.items() if k in identity})
    store.set_meta(ORIGIN_KEY, ORIGIN)
    store.set_meta("status", "running")
    store.close()
    atomic_write(d / "config.yaml", dump_yaml(recorded).encode())
    os.replace(new, d / "run.db")
    return RunStore(d / "run.db")


def load_wrapper_config(run_dir: Path, registry: Any) -> ResolvedConfig:
    """The resolved config of a wrapper's run, after checking that it is one."""
    no_imports_from(run_dir)  # a module shipped inside the run is never imported
    check_run_files(run_dir)  # no link, no FIFO among the run's files
    if not (run_dir / "run.db").is_file() or not (run_dir / "config.yaml").is_file():
        raise RunStateError(
            f"{run_dir} is not a spwrap run (no run.db and config.yaml); make one with "
            f"SelfPlayWrapper(env_fn, teams, run_dir=...)"
        )
    if made_by(run_dir) != ORIGIN:
        raise RunStateError(
            f"{run_dir} was made by spwrap run, not by SelfPlayWrapper: continue it "
            f"with spwrap resume {run_dir} (its phases would lose versions added here)"
        )
    tree = load_file(run_dir / "config.yaml")
    tree["run_dir"] = str(run_dir)
    return resolve(tree, registry)


def check_identity(store: RunStore, cfg: ResolvedConfig) -> None:
    """Refuse a ``config.yaml`` edited since the run was made (a key spwrap added since,
    with its default, is not an edit; only the keys the run recorded are compared, so a run
    made before :data:`WRAPPER_KEYS`, which recorded every key, compares them all)."""
    old, new = flatten(store.meta("config") or {}), flatten(run_identity(cfg))
    edited = sorted(k for k in old if old[k] != new.get(k, old[k]) or k not in new)
    if edited:
        raise RunStateError(
            f"{cfg.run_dir}/config.yaml differs from the config the run was made with "
            f"({', '.join(edited[:4])}); restore it"
        )


def write_metrics(store: RunStore, run_dir: Path, team_order: Sequence[str]) -> None:
    """``metrics.csv`` from the versions' metrics in ``run.db`` (one row per trained
    version, in round and team order): rewritten whole, so a kill at any moment leaves it
    matching the archive once the run is reopened."""
    order = {t: i for i, t in enumerate(team_order)}
    trained = [v for v in store.versions() if v.round >= 0]
    write_rows(
        run_dir,
        (
            {"round": v.round, "team": v.team, "population": v.population}
            | {"version": v.id, "timesteps": v.timesteps}
            | dict(v.metrics)
            for v in sorted(trained, key=lambda v: (v.round, order.get(v.team, 0), v.idx))
        ),
    )
