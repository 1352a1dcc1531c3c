"""The run store: one SQLite file (``RUN/run.db``) with every fact of a run.

Tables:
    versions: one row per archived policy version (the archive's index).
    episodes: one row per training episode (learner version, opponent versions, outcome).
    picks: one row per opponent pick of a sampler.
    phases: one row per completed training phase (round, team, population) with the state
        needed to resume after it (sampler state, learner checkpoint).
    meta: key/value facts of the run.
    matches: one row per evaluation match (frozen versions of every team, env, seed) with the
        outcome of each episode played; the evaluation cache (:mod:`spwrap.evaluation`).

Rows are written in transactions after the files they point to are safely on disk, so a
killed run never has a row for a half-written file.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

SCHEMA = """
CREATE TABLE IF NOT EXISTS versions(
    id TEXT PRIMARY KEY, team TEXT NOT NULL, population INTEGER NOT NULL,
    idx INTEGER NOT NULL, round INTEGER NOT NULL, timesteps INTEGER NOT NULL,
    sha256 TEXT NOT NULL, path TEXT NOT NULL, created_at TEXT NOT NULL,
    metrics TEXT NOT NULL DEFAULT '{}', UNIQUE(team, population, idx));
CREATE TABLE IF NOT EXISTS episodes(
    id INTEGER PRIMARY KEY AUTOINCREMENT, round INTEGER NOT NULL, team TEXT NOT NULL,
    population INTEGER NOT NULL, learner_version TEXT NOT NULL,
    opponent_version TEXT NOT NULL, opponents TEXT NOT NULL, winner TEXT,
    length INTEGER NOT NULL, returns TEXT NOT NULL, timesteps INTEGER NOT NULL);
CREATE TABLE IF NOT EXISTS picks(
    id INTEGER PRIMARY KEY AUTOINCREMENT, round INTEGER NOT NULL, team TEXT NOT NULL,
    population INTEGER NOT NULL, learner_version TEXT NOT NULL,
    opponent_team TEXT NOT NULL, opponent_version TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS phases(
    round INTEGER NOT NULL, team TEXT NOT NULL, population INTEGER NOT NULL,
    seq INTEGER NOT NULL, completed_at TEXT NOT NULL, state TEXT NOT NULL,
    PRIMARY KEY(round, team, population));
CREATE TABLE IF NOT EXISTS meta(key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS matches(
    key TEXT PRIMARY KEY, players TEXT NOT NULL, env TEXT NOT NULL, seed INTEGER NOT NULL,
    deterministic INTEGER NOT NULL, episodes INTEGER NOT NULL, results TEXT NOT NULL,
    created_at TEXT NOT NULL, updated_at TEXT NOT NULL);
"""


@dataclass(frozen=True)
class VersionInfo:
    """The metadata of one archived version (a row of ``versions``)."""

    id: str
    team: str
    population: int
    idx: int
    round: int
    timesteps: int
    sha256: str
    path: str
    created_at: str
    metrics: dict[str, Any]

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> VersionInfo:
        d = dict(row)
        d["metrics"] = json.loads(d["metrics"] or "{}")
        return cls(**d)


@dataclass(frozen=True)
class EpisodeRow:
    """One finished training episode, as stored in ``episodes``."""

    round: int
    team: str
    population: int
    learner_version: str
    opponents: dict[str, str]
    winner: str | None
    length: int
    returns: dict[str, float]
    timesteps: int


class RunStore:
    """Access to ``run.db``. One writer (the trainer); readers may open it at any time."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.conn = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False)
        self.conn.row_factory = sqlite3.Row
        self.conn.execute("PRAGMA journal_mode=WAL")
        self.conn.execute("PRAGMA synchronous=FULL")
        self.conn.executescript(SCHEMA)

    def close(self) -> None:
        self.conn.close()

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        """A write transaction: everything inside commits together or not at all."""
        self.conn.execute("BEGIN IMMEDIATE")
        try:
            yield self.conn
        except BaseException:
            self.conn.execute("ROLLBACK")
            raise
        self.conn.execute("COMMIT")

    # versions ---------------------------------------------------------------------------
    def insert_version(self, v: VersionInfo, conn: sqlite3.Connection | None = None) -> None:
        (conn or self.conn).execute(
            "INSERT INTO versions(id, team, population, idx, round, timesteps, sha256, path,"
            " created_at, metrics) VALUES (?,?,?,?,?,?,?,?,?,?)",
            (v.id, v.team, v.population, v.idx, v.round, v.timesteps, v.sha256, v.path,
             v.created_at, json.dumps(v.metrics)),
        )

    def versions(self, team: str | None = None, population: int | None = None) -> list[VersionInfo]:
        sql, args = "SELECT * FROM versions WHERE 1=1", []
        if team is not None:
            sql += " AND team = ?"
            args.append(team)
        if population is not None:
            sql += " AND population = ?"
            args.append(population)
        sql += " ORDER BY team, round, population, idx"
        return [VersionInfo.from_row(r) for r in self.conn.execute(sql, args)]

    def version(self, version_id: str) -> VersionInfo | None:
        row = self.conn.execute("SELECT * FROM versions WHERE id = ?", (version_id,)).fetchone()
        return VersionInfo.from_row(row) if row else None

    # episodes and picks -----------------------------------------------------------------
    def add_episodes(self, rows: Iterable[EpisodeRow], conn: sqlite3.Connection | None = None) -> None:
        (conn or self.conn).executemany(
            "INSERT INTO episodes(round, team, population, learner_version, opponent_version,"
            " opponents, winner, length, returns, timesteps) VALUES (?,?,?,?,?,?,?,?,?,?)",
            [(e.round, e.team, e.population, e.learner_version,
              "+".join(e.opponents.values()), json.dumps(e.opponents), e.winner, e.length,
              json.dumps(e.returns), e.timesteps) for e in rows],
        )

    def add_picks(self, rows: Sequence[tuple[int, str, int, str, str, str]],
                  conn: sqlite3.Connection | None = None) -> None:
        """Rows of (round, team, population, learner_version, opponent_team, opponent_version)."""
        (conn or self.conn).executemany(
            "INSERT INTO picks(round, team, population, learner_version, opponent_team,"
            " opponent_version) VALUES (?,?,?,?,?,?)", rows)

    def episodes(self, team: str | None = None) -> list[sqlite3.Row]:
        if team is None:
            return list(self.conn.execute("SELECT * FROM episodes ORDER BY id"))
        return list(self.conn.execute("SELECT * FROM episodes WHERE team = ? ORDER BY id", (team,)))

    # phases -----------------------------------------------------------------------------
    def complete_phase(self, round: int, team: str, population: int, seq: int, created_at: str,
                       state: dict[str, Any], conn: sqlite3.Connection | None = None) -> None:
        (conn or self.conn).execute(
            "INSERT OR REPLACE INTO phases(round, team, population, seq, completed_at, state)"
            " VALUES (?,?,?,?,?,?)", (round, team, population, seq, created_at, json.dumps(state)))

    def last_phase(self) -> sqlite3.Row | None:
        return self.conn.execute("SELECT * FROM phases ORDER BY seq DESC LIMIT 1").fetchone()

    def phase_seqs(self) -> list[int]:
        return [r["seq"] for r in self.conn.execute("SELECT seq FROM phases ORDER BY seq")]

    def phase_state(self, seq: int) -> dict[str, Any]:
        row = self.conn.execute("SELECT state FROM phases WHERE seq = ?", (seq,)).fetchone()
        return json.loads(row["state"]) if row else {}

    # meta -------------------------------------------------------------------------------
    def set_meta(self, key: str, value: Any, conn: sqlite3.Connection | None = None) -> None:
        (conn or self.conn).execute("INSERT OR REPLACE INTO meta(key, value) VALUES (?, ?)",
                                    (key, json.dumps(value)))

    def meta(self, key: str, default: Any = None) -> Any:
        row = self.conn.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return json.loads(row["value"]) if row else default
