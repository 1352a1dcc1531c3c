"""The run directory as the trainer writes it: created or reopened under its lock, cleaned
after a kill, and its human-readable logs (``metrics.csv``, TensorBoard).

A new run's ``run.db`` appears (by a rename) only once it holds the schema and the resolved
config and ``config.yaml`` is written: a folder with a ``run.db`` is a run, resumable from
any moment. A run that fails before its first phase leaves nothing behind.
"""

from __future__ import annotations

import os
import shutil
import threading
from pathlib import Path
from typing import Any

from spwrap.config.schema import ResolvedConfig, run_identity
from spwrap.config.tree import dump_yaml, flatten
from spwrap.errors import RunStateError
from spwrap.storage.archive import Archive, atomic_write
from spwrap.storage.lock import RunLock
from spwrap.storage.metrics import (
    METRIC_FIELDS,
    append_metrics,
    last_rows,
    metrics_path,
    write_metrics,
)
from spwrap.storage.store import RunStore
from spwrap.training import online_gauntlet
from spwrap.trust import inside, new_run_folder

#: The per-phase statistics written to TensorBoard as ``selfplay/<key>``.
TB_KEYS = ("win_rate", "draw_rate", "mean_reward", "mean_ep_length", "episodes", "elo")


class RunDirectory:
    """The one writer's handle on a run directory: its lock, its store and its files.

    Args:
        cfg: the resolved config (``cfg.run_dir`` is the directory).
        resume: open an existing run instead of creating one.
    """

    def __init__(self, cfg: ResolvedConfig, resume: bool) -> None:
        self.cfg = cfg
        self.path = Path(cfg.run_dir)
        self.resuming = resume
        self.lock = RunLock(self.path)
        self.metrics_path = metrics_path(self.path)
        #: the columns of metrics.csv: the gauntlet's too with ``eval_every``
        self.fields = list(METRIC_FIELDS)
        if cfg.raw.eval_every is not None:
            self.fields += online_gauntlet.columns(cfg.env.item, cfg.env.params)
        self._created = False
        self._existing: set[str] = set()
        self._tb: dict[str, Any] = {}
        self._hook: Any = None
        self.store: RunStore | None = None

    # --- opening ----------------------------------------------------------------------
    def open(self) -> RunStore:
        """Take the run's write lock, then open (resume) or create (run) its store."""
        d = self.path
        if self.resuming:
            if not (d / "run.db").is_file():
                raise RunStateError(
                    f"{d} is not a spwrap run (no run.db); start one with spwrap run"
                )
            self.lock.acquire()
            try:
                RunStore.reader(d / "run.db").close()  # a spwrap database, as a reader sees it
                self.store = RunStore(d / "run.db")
                slim = self.store.slim()
                if slim is not None:  # before anything is written
                    raise RunStateError(
                        f"{d} is a slim copy of a run (its learner checkpoints and the "
                        f"weights of {len(slim.pruned)} versions were removed): it cannot "
                        f"train further; rerun the sweep: {slim.command}"
                    )
                self._check_config(self.store)
            except BaseException:
                self.close()
                raise
            return self.store
        self._created, self._existing = new_run_folder(
            d, f"continue it with 'spwrap resume {d}' or choose another run_dir="
        )
        self.lock.acquire()
        if (d / "run.db").exists():  # another process made it between our check and the lock
            self.lock.release()
            raise RunStateError(
                f"run directory {d} already holds a run; continue it with "
                f"'spwrap resume {d}' or choose another run_dir="
            )
        try:
            # run.db is made under another name and renamed last: a folder that has a
            # run.db also has its schema, its config in meta and its config.yaml.
            new = d / ".run.db.new"
            for leftover in (new, d / ".run.db.new-wal", d / ".run.db.new-shm"):
                leftover.unlink(missing_ok=True)
            store = RunStore(new)
            store.set_meta("config", run_identity(self.cfg))
            store.close()
            self.write_config()
            os.replace(new, d / "run.db")
            self.store = RunStore(d / "run.db")
        except BaseException:
            self.remove_new()
            raise
        return self.store

    def _check_config(self, store: RunStore) -> None:
        """Refuse to resume with a ``config.yaml`` edited since the run started."""
        stored = store.meta("config")
        now = run_identity(self.cfg)
        if stored is None:  # a run made before spwrap kept its config in run.db
            store.set_meta("config", now)
            return
        old, new = flatten(stored), flatten(now)
        # A key the stored config lacks was added to spwrap since, with its default: not an
        # edit. (A key that no longer exists fails validation before this.)
        keys = sorted(k for k in old if old[k] != new.get(k, old[k]) or k not in new)
        if keys:
            shown = "; ".join(
                f"{k}: {old.get(k, '(unset)')} -> {new.get(k, '(unset)')}" for k in keys[:4]
            ) + ("; ..." if len(keys) > 4 else "")
            raise RunStateError(
                f"{self.path}/config.yaml differs from the config the run was started with "
                f"({shown}); resume refuses, since only rounds= may change (spwrap resume RUN "
                f"rounds=N): restore config.yaml, or start a new run with the new settings"
            )

    def write_config(self) -> None:
        """``config.yaml``: what the run is now (a resume may have raised ``rounds=``)."""
        atomic_write(self.path / "config.yaml", dump_yaml(self.cfg.as_dict()).encode())

    # --- closing ----------------------------------------------------------------------
    def close(self) -> None:
        """Close the logs and the store, release the lock."""
        try:
            for writer in self._tb.values():
                writer.close()
        except OSError:
            pass  # a log that cannot be flushed (a full disk) is no reason to keep the lock
        finally:
            self._tb = {}
            if self._hook is not None:
                threading.excepthook, self._hook = self._hook, None
        if self.store is not None:
            self.store.close()
        self.lock.release()

    def remove_new(self) -> None:
        """A new run that failed before its first phase leaves nothing behind."""
        self.close()
        if self._created:
            shutil.rmtree(self.path, ignore_errors=True)
            return
        for name in set(os.listdir(self.path)) - self._existing:  # only what we made
            path = self.path / name
            if path.is_dir():
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)

    # --- after a kill -----------------------------------------------------------------
    def resume_point(self, store: RunStore, archive: Archive) -> dict[str, Any] | None:
        """The state of the last committed phase (with its ``seq``), or ``None`` when no
        phase was committed; versions and learner files of later phases are discarded."""
        last = store.last_phase()
        keep: set[str] = set()
        for seq in store.phase_seqs():
            keep.update(store.phase_state(seq)["versions"])
        store.check_values()  # every value's type, before anything is changed
        archive.verify(keep)  # every committed version, before anything is changed
        archive.discard_after(keep)
        if last is None:  # killed before its first phase: it starts again from nothing
            self.prune_checkpoints(set())
            shutil.rmtree(self.path / "tb", ignore_errors=True)
            self.metrics_path.unlink(missing_ok=True)
            return None
        state = store.phase_state(last["seq"])
        for name, rel in state["learners"].items():
            inside(self.path, rel, ("learners",), f"learner checkpoint {name}")
        return state | {"seq": int(last["seq"])}

    def prune_checkpoints(self, keep: set[str]) -> None:
        """Delete every learner file whose stem (``<team>-p<pop>-s<seq>``, shared by all the
        files of one checkpoint) no committed phase points to; leftovers of older formats
        and temp files go too. Called only while no phase is training (a worker may be
        writing its files)."""
        stems = {Path(k).name.split(".")[0] for k in keep}
        folder = self.path / "learners"
        if not folder.is_dir():  # killed before the first checkpoint was written
            return
        for p in folder.iterdir():
            if p.name.split(".")[0] not in stems:
                p.unlink(missing_ok=True)

    # --- logs -------------------------------------------------------------------------
    def _quiet_tb_threads(self) -> None:
        """TensorBoard writes its events in a thread of its own; an error there (a full disk)
        is raised again in this thread at the next flush, where the trainer makes it one
        line. Until :meth:`close`, that thread's error prints no traceback of its own."""
        if self._hook is not None:
            return
        previous = self._hook = threading.excepthook

        def hook(args: threading.ExceptHookArgs) -> None:
            if type(args.thread).__name__ == "_AsyncWriterThread" and isinstance(
                args.exc_value, OSError
            ):
                return
            previous(args)

        threading.excepthook = hook

    def rebuild_metrics(self, store: RunStore) -> None:
        """``metrics.csv`` from the committed phases: a run killed between a commit and the
        row it appends, or after the row of a phase it then lost, reads as an uninterrupted
        one."""
        rows = []
        for seq in store.phase_seqs():
            state = store.phase_state(seq)
            if seq == 0:
                continue
            if "metrics" not in state:  # a run made before phases kept their metrics
                return
            rows.append(state["metrics"])
        write_metrics(self.path, rows, self.fields)

    def log_phase(self, name: str, metrics: dict[str, Any]) -> None:
        """A committed phase's metrics: to TensorBoard (``selfplay/*`` under ``tb/<name>``, at
        the learner's timesteps) and a row of ``metrics.csv``."""
        writer = self._tb.get(name)
        if writer is None:
            from torch.utils.tensorboard import SummaryWriter

            self._quiet_tb_threads()
            writer = self._tb[name] = SummaryWriter(log_dir=str(self.path / "tb" / name))
        step = metrics["timesteps"]
        for key in TB_KEYS:
            if metrics[key] is not None:  # a rate over no episode is no point
                writer.add_scalar(f"selfplay/{key}", metrics[key], step)
        writer.add_scalar("selfplay/round", metrics["round"], step)
        for key, value in metrics.items():  # the online gauntlet (eval_every), when due
            if key.startswith(online_gauntlet.PREFIX):
                ref = key[len(online_gauntlet.PREFIX) :]
                writer.add_scalar(f"selfplay/gauntlet/{ref}", value, step)
        writer.flush()
        append_metrics(self.path, metrics, self.fields)

    def last_metrics(self) -> dict[str, dict[str, str]]:
        """Each team's last row of ``metrics.csv`` (none before the first phase)."""
        return last_rows(self.path)
