"""A sweep's runs as its driver sees them, read from their run directories.

A run directory is the truth about a run (``SWEEP/status.json`` is only the driver's last
word). :func:`inspect_run` says what a run needs before the driver touches it: ``new``,
``resume``, ``done``, or ``failed`` with why. :func:`refresh` reads a run's progress into
its :class:`RunRow` (``run.db`` in reader mode, ``metrics.csv``): no messages between the
driver and its workers.
"""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from spwrap.config.schema import run_identity
from spwrap.config.tree import flatten, load_file
from spwrap.errors import SpwrapError
from spwrap.storage.metrics import win_rates
from spwrap.storage.store import RunStore
from spwrap.sweep.plan import Cell

Status = Literal["pending", "running", "done", "failed", "in use", "interrupted"]


@dataclass
class RunRow:
    """What the driver knows about one run (one row of the progress table)."""

    name: str
    dir: Path
    rounds: int
    steps_per_round: int
    status: Status = "pending"
    error: str | None = None
    trained: bool = False
    started: float | None = None
    ended: float | None = None
    round: int = 0
    phases: int = 0
    versions: int = 0
    episodes: int = 0
    win_rates: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    traceback: str = ""  # of an unexpected error (not a SpwrapError), for status.json

    @property
    def steps(self) -> int:
        """Learner timesteps of the committed phases."""
        return self.phases * self.steps_per_round

    @property
    def elapsed(self) -> float | None:
        if self.started is None:
            return None
        return (self.ended or time.time()) - self.started

    def as_dict(self) -> dict[str, Any]:
        return {
            "status": self.status,
            "error": self.error,
            "trained": self.trained,
            "round": self.round,
            "rounds": self.rounds,
            "steps": self.steps,
            "elapsed": None if self.elapsed is None else round(self.elapsed, 1),
            "win_rates": self.win_rates,
            **({"traceback": self.traceback} if self.traceback else {}),
        }


def inspect_run(cell: Cell) -> tuple[Literal["new", "resume", "done", "failed"], str | None]:
    """What a run directory needs, read without changing it: ``new`` (no ``run.db``),
    ``resume``, ``done`` (complete with the sweep's rounds), or ``failed`` with why."""
    db = cell.dir / "run.db"
    if not db.exists():
        return "new", None
    try:
        store = RunStore.reader(db, busy_timeout=10.0)
        try:
            status = store.meta("status")
            stored = store.meta("config")
        finally:
            store.close()
        rounds = load_file(cell.dir / "config.yaml").get("rounds")
    except SpwrapError as exc:
        return "failed", str(exc)
    except sqlite3.Error as exc:
        return "failed", f"cannot read {db}: {exc}"
    if isinstance(stored, Mapping):
        a, b = flatten(stored), flatten(run_identity(cell.cfg))
        keys = sorted(k for k in a if k not in b or a[k] != b[k])
        if keys:
            shown = "; ".join(f"{k}: {a[k]} -> {b.get(k, '(unset)')}" for k in keys[:3])
            return "failed", (
                f"{cell.dir} holds another run than the sweep's {cell.name} "
                f"({shown}); move it away, or choose another sweep_dir="
            )
    wanted = cell.cfg.raw.rounds
    if isinstance(rounds, int) and rounds > wanted:
        return "failed", (f"{cell.dir} has {rounds} rounds, more than the sweep's rounds={wanted}")
    if status == "complete" and rounds == wanted:
        return "done", None
    return "resume", None


def last_win_rates(parsed: Sequence[tuple[int, str, float | None]]) -> dict[str, float]:
    """Each team's win rate in the last round of ``metrics.csv`` rows (mean over the
    populations that finished an episode)."""
    if not parsed:
        return {}
    last = max(p[0] for p in parsed)
    teams: dict[str, list[float]] = {}
    for rnd, team, wr in parsed:
        if rnd == last and wr is not None:
            teams.setdefault(team, []).append(wr)
    return {t: sum(v) / len(v) for t, v in teams.items()}


def refresh(row: RunRow, live_db: bool = True) -> None:
    """Read a run's progress from its directory: ``run.db`` in reader mode (never blocks a
    writer) and ``metrics.csv``. ``live_db=False`` (a cluster, where the run's writer may be
    another host: SQLite's WAL mode works only between processes of one host, so a network
    filesystem must not carry a live run.db to a reader) counts the phases in
    ``metrics.csv`` only, a plain file the trainer appends to after each commit."""
    parsed = win_rates(row.dir)
    row.win_rates = last_win_rates(parsed)
    if not live_db:
        row.phases = len(parsed)
        row.round = max((p[0] for p in parsed), default=-1) + 1
        return
    db = row.dir / "run.db"
    if not db.is_file():
        return
    try:
        store = RunStore.reader(db, busy_timeout=2.0)
        try:
            progress = store.progress()
        finally:
            store.close()
    except (SpwrapError, sqlite3.Error):
        return
    row.versions, row.episodes = progress.versions, progress.episodes
    row.phases = progress.phases
    row.round = 0 if progress.last_round is None else progress.last_round + 1
