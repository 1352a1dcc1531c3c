"""A slim copy of a sweep: only what its results page reads (``scripts/results.py --slim``).

A sweep kept as data (``results/``) needs, to regenerate its page playing nothing, each
run's ``run.db`` (the versions' rows and hashes, the phases, the match cache),
``config.yaml``, ``metrics.csv`` and the weights of the versions the page plays (its GIF's).
:func:`slim_sweep` removes the rest from every evaluated run of the sweep:

- the weight files of every other version (:meth:`~spwrap.storage.archive.Archive.prune`:
  their rows stay, and the store records them with the sweep command that rebuilds them,
  so a command that needs one says so in one line);
- the learner checkpoints (``learners/``) and the TensorBoard logs (``tb/``): a slim run
  cannot train further (``spwrap resume`` says so in one line); and the run's own figures
  (``figures/``: the evaluation commands draw them again, the page draws its own);
- the training's per-episode log in run.db (the ``episodes`` and ``picks`` rows; each
  phase's summary stays in ``metrics.csv``), so ``spwrap report`` of a slim run has no
  opponent-sampling heatmap and says why; and of each phase's state but the last's, all but
  the versions it committed (its metrics are the phase's row of ``metrics.csv``; the
  learners' files, the samplers' pools and the online ratings serve only resuming);
- the cached matches the page did not read (those of other evaluations: other episodes,
  versions or env overrides); a match the page looked up in the caches of several runs (one
  between two runs' versions) is kept in one of them. The kept rows of schema version 1 are
  rewritten in version 2's form (:meth:`~spwrap.storage.store.RunStore.upgrade_matches`).

What stays is exactly what the page command read while it made the page, so the same
command, run on the slim copy, plays nothing and writes the same page.
"""

from __future__ import annotations

import shutil
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from pathlib import Path

from spwrap.storage.archive import Archive
from spwrap.storage.lock import LOCK_NAME, RunLock
from spwrap.storage.store import RunStore
from spwrap.sweep.spec import SweepRun

__all__ = ["SlimReport", "slim_sweep"]

#: What a slim copy keeps of each phase's state but the last's (its metrics are in
#: metrics.csv; the rest serves resuming).
PHASE_KEYS = ("versions",)
#: Folders of a run that a slim copy drops whole (nothing the page or a reader needs).
DROPPED = ("learners", "tb", "figures")


@dataclass
class SlimReport:
    """What :func:`slim_sweep` kept and removed, over all the runs it slimmed."""

    runs: int = 0
    versions_kept: int = 0
    versions_pruned: int = 0
    matches_kept: int = 0
    matches_removed: int = 0

    def line(self) -> str:
        return (
            f"slimmed {self.runs} runs: kept the weights of {self.versions_kept} versions "
            f"(removed {self.versions_pruned}), {self.matches_kept} cached matches "
            f"(removed {self.matches_removed}), no learner checkpoints, TensorBoard logs or "
            f"per-episode training log"
        )


def _rows(run: SweepRun) -> dict[str, int]:
    """Each cached match of ``run``: its stored episodes."""
    store = RunStore.reader(run.dir / "run.db")
    try:
        return {m.key: len(m.results) for m in store.matches()}
    finally:
        store.close()


def _homes(
    members: Sequence[SweepRun],
    rows: dict[str, dict[str, int]],
    lookups: Collection[tuple[str, tuple[str, ...]]],
) -> set[tuple[str, str]]:
    """``(run name, key)`` of the rows to keep so that every lookup finds its row: in a
    cache it was looked up in, the one with the most episodes (the first run in the
    sweep's order on a tie), unless one of its caches already keeps it."""
    name_of = {str((m.dir / "run.db").resolve()): m.name for m in members}
    order = {m.name: i for i, m in enumerate(members)}
    keep: set[tuple[str, str]] = set()
    for key, dbs in sorted(lookups):
        names = [name_of[d] for d in dbs if d in name_of]
        have = [n for n in names if key in rows[n]]
        if not have or any((n, key) in keep for n in have):
            continue
        keep.add((max(have, key=lambda n: (rows[n][key], -order[n])), key))
    return keep


def slim_sweep(
    members: Sequence[SweepRun],
    lookups: Collection[tuple[str, tuple[str, ...]]],
    versions: Collection[tuple[str, str]],
    command: str,
) -> SlimReport:
    """Make ``members`` (the page's runs) a slim copy of themselves.

    Args:
        members: the runs the page evaluated.
        lookups: the page's match lookups, ``(key, the run.db files it was looked up
            in)`` (:class:`~spwrap.evaluation.engine.cache.ReadLog`).
        versions: ``(run dir, version id)`` of the versions whose weights the page loaded.
        command: the sweep command that rebuilds the full runs (recorded in each run and
            named by every command that needs a removed file).

    Raises:
        RunLockedError: a run is being trained (nothing of it is touched).
    """
    rows = {m.name: _rows(m) for m in members}
    homes = _homes(members, rows, lookups)
    report = SlimReport()
    for m in members:
        drop = [k for k in rows[m.name] if (m.name, k) not in homes]
        keep = {vid for d, vid in versions if Path(d).resolve() == m.dir.resolve()}
        had_lock = (m.dir / LOCK_NAME).exists()
        try:
            with RunLock(m.dir):
                store = RunStore(m.dir / "run.db")
                try:
                    store.delete_matches(drop)
                    store.upgrade_matches()
                    store.delete_training_log()
                    store.trim_phase_states(PHASE_KEYS)
                    archive = Archive(m.dir, store)
                    gone = archive.prune(keep, command)
                    for name in DROPPED:
                        folder = m.dir / name
                        if folder.is_dir() and not folder.is_symlink():
                            shutil.rmtree(folder)
                    store.compact(journal="delete")
                    n_versions = len(store.versions())
                finally:
                    store.close()
        finally:
            if not had_lock:
                (m.dir / LOCK_NAME).unlink(missing_ok=True)
        report.runs += 1
        report.versions_pruned += len(gone)
        report.versions_kept += n_versions - len(archive.slim.pruned if archive.slim else ())
        report.matches_removed += len(drop)
        report.matches_kept += len(rows[m.name]) - len(drop)
    return report
