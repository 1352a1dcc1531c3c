"""The run directory of a :class:`~spwrap.wrapper.selfplay_wrapper.SelfPlayWrapper`: an ordinary run.

A wrapper's run has what ``spwrap run`` writes (``run.db`` with its schema and the run's
config in ``meta``, ``config.yaml``, ``archive/``, ``metrics.csv``) and one more ``meta`` key,
``made_by: SelfPlayWrapper``: it has no trainer phases, so ``spwrap resume`` refuses it and
``SelfPlayWrapper.open`` refuses a trainer's run. ``run.db`` appears by a rename once it holds
its schema and config and ``config.yaml`` is written, as in the trainer: a folder with a
``run.db`` is a whole run.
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
    store = RunStore(new)
    store.set_meta("config", run_identity(cfg))
    store.set_meta(ORIGIN_KEY, ORIGIN)
    store.set_meta("status", "running")
    store.close()
    atomic_write(d / "config.yaml", dump_yaml(cfg.as_dict()).encode())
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
    with its default, is not an edit)."""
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
