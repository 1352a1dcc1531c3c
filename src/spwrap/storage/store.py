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
    match_parts: the texts that many matches share (an env's fingerprint, a player's
        identity), each stored once; a ``matches`` row names them by id.

Rows are written in transactions after the files they point to are safely on disk, so a
killed run never has a row for a half-written file.

A store opens in one of two modes. ``"write"`` (the trainer) creates the schema in a new
database and records its version in ``meta``. ``"read"`` (tournament, report, play,
crosstest) never creates a database or a table other than the cache's (``matches``,
``match_parts``), checks that the file is a spwrap run database of a version it knows, and
may write only the cache's tables (an SQLite authorizer refuses every other write). Both
wait up to ``busy_timeout`` seconds for another process's write instead of failing with
"database is locked".
"""

from __future__ import annotations

import json
import os
import sqlite3
from collections.abc import Collection, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal, NamedTuple

from spwrap.errors import RunStateError, cut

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
    created_at TEXT NOT NULL, updated_at TEXT NOT NULL) WITHOUT ROWID;
CREATE TABLE IF NOT EXISTS match_parts(id INTEGER PRIMARY KEY, text TEXT NOT NULL UNIQUE);
"""

#: Version of the schema above, kept in ``meta`` as ``schema_version``. Databases written
#: before it was recorded have the same tables and count as version 1. Version 2 stores a
#: match's env and players once in ``match_parts`` and its episodes column-wise (a third of
#: the bytes of a row), in a table without rowid (the key is stored once, not again in an
#: index); rows of version 1 (whole texts, a dict per episode) are read as they are, and a
#: version 1 database gets ``match_parts`` when a match is next stored in it.
SCHEMA_VERSION = 2
#: The evaluation cache: the tables a reader may create (when missing) and write.
CACHE_TABLES = ("matches", "match_parts")


def _schema_columns() -> dict[str, list[str]]:
    conn = sqlite3.connect(":memory:")
    try:
        conn.executescript(SCHEMA)
        names = [
            r[0]
            for r in conn.execute(
                "SELECT name FROM sqlite_master WHERE type = 'table' AND name NOT LIKE 'sqlite_%'"
            )
        ]
        return {n: [r[1] for r in conn.execute(f"PRAGMA table_info({n})")] for n in names}
    finally:
        conn.close()


#: table -> its columns, in order.
TABLES = _schema_columns()


def _column_types() -> dict[str, tuple[type, bool]]:
    """column name -> (the Python type SQLite returns for its declared type, may be NULL),
    for every column whose name means the same type in every table (``id`` is TEXT in
    ``versions`` and INTEGER elsewhere: checked by :class:`VersionInfo`)."""
    conn = sqlite3.connect(":memory:")
    try:
        conn.executescript(SCHEMA)
        seen: dict[str, set[tuple[type, bool]]] = {}
        for name in TABLES:
            for r in conn.execute(f"PRAGMA table_info({name})"):
                kind = int if r[2] == "INTEGER" else str
                nullable = not r[3] and not r[5]
                seen.setdefault(r[1], set()).add((kind, nullable))
        return {c: next(iter(v)) for c, v in seen.items() if len(v) == 1}
    finally:
        conn.close()


#: column -> (type, nullable): what every value read back must be (:func:`_checked_row`).
COLUMN_TYPES = _column_types()


def _checked_row(cursor: sqlite3.Cursor, values: tuple[Any, ...]) -> sqlite3.Row:
    """The row factory of every connection: a value of the wrong type in a column (a text
    ``round``, a float ``length``: a crafted or edited run.db) is one
    :class:`~spwrap.errors.RunStateError`, never a TypeError further on."""
    for (name, *_), value in zip(cursor.description, values, strict=True):
        want = COLUMN_TYPES.get(name)
        if want is None or (value is None and want[1]):
            continue
        kind = want[0]
        if type(value) is not kind:
            shown = cut(value, 40)
            raise RunStateError(
                f"run.db holds {shown} ({type(value).__name__}) in column {name!r}, where "
                f"spwrap writes {'an integer' if kind is int else 'text'}: the run database "
                f"was edited or crafted; restore run.db from a backup"
            )
    return sqlite3.Row(cursor, values)


# What a reader's connection may do besides reading (sqlite3 authorizer action codes).
_READER_ALLOWED = {
    sqlite3.SQLITE_SELECT,
    sqlite3.SQLITE_READ,
    sqlite3.SQLITE_TRANSACTION,
    sqlite3.SQLITE_FUNCTION,
    sqlite3.SQLITE_SAVEPOINT,
    getattr(sqlite3, "SQLITE_RECURSIVE", 33),
}
_READER_WRITES = {sqlite3.SQLITE_INSERT, sqlite3.SQLITE_UPDATE, sqlite3.SQLITE_DELETE}
_READER_PRAGMAS = {"table_info", "table_xinfo", "quick_check", "integrity_check"}


def _reader_authorizer(
    action: int, arg1: str | None, arg2: str | None, db: str | None, source: str | None
) -> int:
    if action in _READER_ALLOWED:
        return sqlite3.SQLITE_OK
    if action in _READER_WRITES and arg1 in CACHE_TABLES:
        return sqlite3.SQLITE_OK
    if action == sqlite3.SQLITE_PRAGMA and (arg2 is None or arg1 in _READER_PRAGMAS):
        return sqlite3.SQLITE_OK
    return sqlite3.SQLITE_DENY


def _loads(text: Any, what: str) -> Any:
    try:
        return json.loads(text)
    except (TypeError, ValueError):
        raise RunStateError(
            f"run.db holds a corrupt {what} (not JSON: {str(text)[:40]!r}); "
            f"restore run.db from a backup"
        ) from None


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
        d["metrics"] = _loads(d["metrics"] or "{}", f"metrics of version {cut(d.get('id'))}")
        bad = next(
            (
                k
                for k, ok in (
                    ("id", isinstance(d["id"], str) and d["id"]),
                    ("metrics", isinstance(d["metrics"], dict)),
                    ("round", -1 <= d["round"] < 2**31),
                    ("population", 0 <= d["population"] < 2**31),
                    ("idx", 0 <= d["idx"] < 2**31),
                    ("timesteps", 0 <= d["timesteps"] < 2**63),
                )
                if not ok
            ),
            None,
        )
        if bad is not None:
            raise RunStateError(
                f"run.db holds version {cut(d['id'], 40)} with {bad} {cut(d[bad], 40)}, which "
                f"spwrap never writes: the run database was edited or crafted; restore run.db "
                f"from a backup"
            )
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
    """Access to ``run.db``. One writer (the trainer); readers may open it at any time.

    Args:
        path: the database file (``RUN/run.db``).
        mode: ``"write"`` creates the schema in a new (or empty) database; ``"read"`` only
            checks it, never creates the file, and may write only the ``matches`` cache.
        busy_timeout: seconds to wait for another connection's write lock.

    Raises:
        RunStateError: the file is not a spwrap run database, or one of a newer schema.
    """

    def __init__(
        self, path: str | Path, mode: Literal["write", "read"] = "write", busy_timeout: float = 30.0
    ) -> None:
        if mode not in ("write", "read"):
            raise ValueError(f"mode={mode!r}: use 'write' or 'read'")
        self.path = Path(path)
        self.mode = mode
        #: the run (its folder or run.db) cannot be written: a reader reads it as it is
        self.read_only = self.path.exists() and not (
            os.access(self.path, os.W_OK) and os.access(self.path.parent, os.W_OK)
        )
        self.conn = self._connect(busy_timeout)
        try:
            self._check_schema()
            if mode == "write":
                self.conn.execute("PRAGMA journal_mode=WAL")
                self.conn.execute("PRAGMA synchronous=FULL")
            else:
                self.conn.set_authorizer(_reader_authorizer)
        except sqlite3.OperationalError as exc:  # locked past the timeout, unreadable, ...
            self.conn.close()
            raise RunStateError(f"cannot open {self.path}: {exc}") from None
        except sqlite3.DatabaseError as exc:  # not a database, malformed
            self.conn.close()
            raise self._not_ours(str(exc)) from None
        except BaseException:
            self.conn.close()
            raise

    @classmethod
    def reader(cls, path: str | Path, busy_timeout: float = 30.0) -> RunStore:
        """Open an existing run database for reading (and for the ``matches`` cache)."""
        return cls(path, mode="read", busy_timeout=busy_timeout)

    def _not_ours(self, why: str) -> RunStateError:
        return RunStateError(
            f"{self.path} is not a spwrap run database: {why}; restore it "
            f"from a backup, or start a new run with spwrap run"
        )

    def _connect(self, busy_timeout: float) -> sqlite3.Connection:
        if self.path.is_dir():
            raise self._not_ours("it is a directory")
        if self.mode == "read":
            if not self.path.exists():
                raise RunStateError(
                    f"{self.path} does not exist: not a spwrap run (make one with spwrap run)"
                )
            if self.read_only:  # nothing may write here: read it as it is, cache aside
                target = self.path.resolve().as_uri() + "?mode=ro&immutable=1"
            else:
                target = self.path.resolve().as_uri() + "?mode=rw"
            uri = True
        else:
            if self.read_only and self.path.exists():
                raise RunStateError(
                    f"{self.path.parent} is read-only: this command writes into the run; "
                    f"make it writable (chmod -R u+w) or work on a copy"
                )
            target, uri = str(self.path), False
        try:
            conn = sqlite3.connect(
                target, uri=uri, timeout=busy_timeout, isolation_level=None, check_same_thread=False
            )
        except sqlite3.Error as exc:
            raise RunStateError(f"cannot open {self.path}: {exc}") from None
        conn.row_factory = _checked_row
        return conn

    def _check_schema(self) -> None:
        """Check that the database holds spwrap's tables (create them in a new one)."""
        objects = {
            (r["type"], r["name"])
            for r in self.conn.execute(
                "SELECT type, name FROM sqlite_master WHERE name NOT LIKE 'sqlite_%'"
            )
        }
        tables = {n for t, n in objects if t == "table"}
        if not tables and not objects:
            if self.mode == "read":
                raise self._not_ours(
                    "it has no tables" if self.path.stat().st_size else "it is empty"
                )
            with self.transaction() as conn:
                for stmt in SCHEMA.split(";"):
                    if stmt.strip():
                        conn.execute(stmt)
                self.set_meta("schema_version", SCHEMA_VERSION, conn)
            return
        missing = sorted(set(TABLES) - tables - set(CACHE_TABLES))
        if missing:
            raise self._not_ours(f"it lacks the tables {', '.join(missing)}")
        foreign = sorted(
            f"{t} {n}"
            for t, n in objects
            if t in ("view", "trigger") or (t == "table" and n not in TABLES)
        )
        if foreign:
            raise self._not_ours(f"it has foreign objects ({', '.join(foreign)})")
        for name in sorted(tables):
            cols = [r["name"] for r in self.conn.execute(f"PRAGMA table_info({name})")]
            if cols != TABLES[name]:
                raise self._not_ours(
                    f"table {name} has columns ({', '.join(cols)}), "
                    f"expected ({', '.join(TABLES[name])})"
                )
        row = self.conn.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
        version = 1
        if row is not None:
            version = _loads(row["value"], "schema_version in meta")
            if not isinstance(version, int) or isinstance(version, bool) or version < 1:
                raise self._not_ours(
                    f"schema_version {row['value']!r} in meta is not a positive integer"
                )
        if version > SCHEMA_VERSION:
            raise RunStateError(
                f"{self.path} has schema version {version}, newer than this "
                f"spwrap's {SCHEMA_VERSION}: upgrade spwrap to read it"
            )
        if "matches" not in tables and not self.read_only:
            # A run from before the evaluation cache: the cache's tables are the ones a
            # reader may add, since they are the ones it may write (``match_parts`` only
            # when a match is stored: opening a run changes nothing else in it).
            self._create("matches")
        if self.mode == "write" and row is None:
            self.set_meta("schema_version", SCHEMA_VERSION)

    def check_values(self) -> None:
        """Read every row of the run's tables (the evaluation cache aside) through the row
        factory's type checks, and every version's ranges: a writer calls it before it
        changes anything, so an edited run.db is refused whole, not half-way."""
        for table in TABLES:
            if table not in CACHE_TABLES:
                for _ in self.conn.execute(f"SELECT * FROM {table}"):  # our own table names
                    pass
        self.versions()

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
            (
                v.id,
                v.team,
                v.population,
                v.idx,
                v.round,
                v.timesteps,
                v.sha256,
                v.path,
                v.created_at,
                json.dumps(v.metrics),
            ),
        )

    def versions(self, team: str | None = None, population: int | None = None) -> list[VersionInfo]:
        sql, args = "SELECT * FROM versions WHERE 1=1", list[Any]()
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
    def add_episodes(
        self, rows: Iterable[EpisodeRow], conn: sqlite3.Connection | None = None
    ) -> None:
        (conn or self.conn).executemany(
            "INSERT INTO episodes(round, team, population, learner_version, opponent_version,"
            " opponents, winner, length, returns, timesteps) VALUES (?,?,?,?,?,?,?,?,?,?)",
            [
                (
                    e.round,
                    e.team,
                    e.population,
                    e.learner_version,
                    "+".join(e.opponents.values()),
                    json.dumps(e.opponents),
                    e.winner,
                    e.length,
                    json.dumps(e.returns),
                    e.timesteps,
                )
                for e in rows
            ],
        )

    def add_picks(
        self,
        rows: Sequence[tuple[int, str, int, str, str, str]],
        conn: sqlite3.Connection | None = None,
    ) -> None:
        """Rows of (round, team, population, learner_version, opponent_team, opponent_version)."""
        (conn or self.conn).executemany(
            "INSERT INTO picks(round, team, population, learner_version, opponent_team,"
            " opponent_version) VALUES (?,?,?,?,?,?)",
            rows,
        )

    def episodes(self, team: str | None = None) -> list[sqlite3.Row]:
        if team is None:
            return list(self.conn.execute("SELECT * FROM episodes ORDER BY id"))
        return list(self.conn.execute("SELECT * FROM episodes WHERE team = ? ORDER BY id", (team,)))

    # phases -----------------------------------------------------------------------------
    def complete_phase(
        self,
        round: int,
        team: str,
        population: int,
        seq: int,
        created_at: str,
        state: dict[str, Any],
        conn: sqlite3.Connection | None = None,
    ) -> None:
        (conn or self.conn).execute(
            "INSERT OR REPLACE INTO phases(round, team, population, seq, completed_at, state)"
            " VALUES (?,?,?,?,?,?)",
            (round, team, population, seq, created_at, json.dumps(state)),
        )

    def last_phase(self) -> sqlite3.Row | None:
        return self.conn.execute("SELECT * FROM phases ORDER BY seq DESC LIMIT 1").fetchone()

    def phase_seqs(self) -> list[int]:
        return [r["seq"] for r in self.conn.execute("SELECT seq FROM phases ORDER BY seq")]

    def phase_state(self, seq: int) -> dict[str, Any]:
        row = self.conn.execute("SELECT state FROM phases WHERE seq = ?", (seq,)).fetchone()
        return _loads(row["state"], f"state of phase {seq}") if row else {}

    def phase_span(self) -> tuple[str | None, str | None]:
        """When the first and the last phase were committed (ISO times; none before any)."""
        first, last = self.conn.execute(
            "SELECT min(completed_at), max(completed_at) FROM phases"
        ).fetchone()
        return first, last

    def progress(self) -> RunProgress:
        """How far the run has trained: its committed phases (phase 0, the initial
        versions, left out), the last round trained, its versions and episodes."""
        n, last = self.conn.execute(
            "SELECT count(*), max(round) FROM phases WHERE seq > 0"
        ).fetchone()
        versions = self.conn.execute("SELECT count(*) FROM versions").fetchone()[0]
        episodes = self.conn.execute("SELECT count(*) FROM episodes").fetchone()[0]
        return RunProgress(
            int(n), None if last is None else int(last), int(versions), int(episodes)
        )

    def set_phase_metrics(self, seq: int, metrics: dict[str, Any]) -> None:
        """Replace the ``metrics`` of committed phase ``seq``'s state (its online gauntlet,
        measured once the phase's versions are committed)."""
        with self.transaction() as conn:
            row = conn.execute("SELECT state FROM phases WHERE seq = ?", (seq,)).fetchone()
            if row is None:
                raise KeyError(f"phase {seq} is not committed")
            state = _loads(row["state"], f"state of phase {seq}")
            state["metrics"] = metrics
            conn.execute("UPDATE phases SET state = ? WHERE seq = ?", (json.dumps(state), seq))

    # meta -------------------------------------------------------------------------------
    def set_meta(self, key: str, value: Any, conn: sqlite3.Connection | None = None) -> None:
        (conn or self.conn).execute(
            "INSERT OR REPLACE INTO meta(key, value) VALUES (?, ?)", (key, json.dumps(value))
        )

    def meta(self, key: str, default: Any = None) -> Any:
        row = self.conn.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return _loads(row["value"], f"meta value {key!r}") if row else default

    # === the trainer: what a learner's committed episodes say ===========================
    # (spwrap.training's SQL beyond the phases, versions, episodes and picks above)
    def episode_opponents(
        self, team: str, population: int
    ) -> list[tuple[dict[str, str], str | None]]:
        """``(opponents, winner)`` of every committed episode of the learner ``(team,
        population)``, in the order they were played (``opponents``: team -> version id,
        ensemble members joined by the pool's separator)."""
        rows = self.conn.execute(
            "SELECT opponents, winner FROM episodes WHERE team = ? AND population = ? ORDER BY id",
            (team, population),
        )
        return [(_loads(r["opponents"], "episode opponents"), r["winner"]) for r in rows]

    # === evaluation: the matches cache, the pick counts, discarded versions ===============
    # (the SQL of spwrap.evaluation and of storage/archive.py; the trainer's is above)
    def match_results(self, key: str) -> list[dict[str, Any]] | None:
        """The stored episodes of match ``key`` (one dict per episode), or ``None``."""
        row = self.conn.execute("SELECT results FROM matches WHERE key = ?", (key,)).fetchone()
        return None if row is None else _results(row["results"], key)

    def _create(self, table: str) -> None:
        """Create the cache's ``table`` as :data:`SCHEMA` writes it (a reader's authorizer
        lets it write rows of the cache, not create tables: lifted for this one
        statement of ours)."""
        stmt = next(s for s in SCHEMA.split(";") if f" {table}(" in s)
        self.conn.set_authorizer(None)
        try:
            self.conn.execute(stmt)
        finally:
            if self.mode == "read":
                self.conn.set_authorizer(_reader_authorizer)

    def _ensure_parts(self) -> None:
        """Add ``match_parts`` to a run of schema version 1, before its first match of
        version 2 is stored."""
        if not self._parts_table():
            self._create("match_parts")

    def _parts_table(self) -> bool:
        return (
            self.conn.execute(
                "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'match_parts'"
            ).fetchone()
            is not None
        )

    def _part(self, conn: sqlite3.Connection, text: str) -> int:
        """The id of ``text`` in ``match_parts``, added if new."""
        conn.execute("INSERT OR IGNORE INTO match_parts(text) VALUES (?)", (text,))
        row = conn.execute("SELECT id FROM match_parts WHERE text = ?", (text,)).fetchone()
        return int(row["id"])

    def _encoded(self, conn: sqlite3.Connection, m: MatchRow) -> tuple[str, str, str]:
        """The ``players``, ``env`` and ``results`` columns of ``m`` in schema 2's form (its
        env and players as ids of ``match_parts``, its episodes column-wise)."""
        players = {t: self._part(conn, json.dumps(p, sort_keys=True)) for t, p in m.players.items()}
        env = str(self._part(conn, m.env))
        return json.dumps(players, sort_keys=True), env, json.dumps(_columns(m.results))

    def _parts(self) -> dict[int, str]:
        """Every text of ``match_parts`` by id (none in a version 1 database)."""
        if not self._parts_table():
            return {}
        return {r["id"]: r["text"] for r in self.conn.execute("SELECT id, text FROM match_parts")}

    def save_matches(self, rows: Sequence[MatchRow]) -> None:
        """Insert or extend match rows in one transaction; a row keeps its first
        ``created_at``. The env and each player are stored once, in ``match_parts``."""
        if self.read_only and rows:
            raise RunStateError(
                f"{self.path.parent} is read-only: the matches played cannot be stored in its "
                f"run.db; make it writable (chmod -R u+w) or work on a copy"
            )
        now = _utc_now()
        if rows:
            self._ensure_parts()
        with self.transaction() as conn:
            for m in rows:
                old = conn.execute(
                    "SELECT created_at FROM matches WHERE key = ?", (m.key,)
                ).fetchone()
                players, env, results = self._encoded(conn, m)
                conn.execute(
                    "INSERT OR REPLACE INTO matches(key, players, env, seed, deterministic,"
                    " episodes, results, created_at, updated_at) VALUES (?,?,?,?,?,?,?,?,?)",
                    (
                        m.key,
                        players,
                        env,
                        m.seed,
                        int(m.deterministic),
                        len(m.results),
                        results,
                        old["created_at"] if old else now,
                        now,
                    ),
                )

    def matches(self) -> list[MatchRow]:
        """Every stored match, oldest first."""
        parts = self._parts()
        rows = self.conn.execute("SELECT * FROM matches ORDER BY created_at, key")
        return [
            MatchRow(
                r["key"],
                _players(r["players"], parts, r["key"]),
                _part_text(r["env"], parts, r["key"]),
                r["seed"],
                bool(r["deterministic"]),
                _results(r["results"], r["key"]),
                r["created_at"],
            )
            for r in rows
        ]

    def pick_counts(self) -> list[PickCount]:
        """How often each opponent version was picked, per round, learner team and opponent
        team (over the ``picks`` table)."""
        rows = self.conn.execute(
            "SELECT round, team, opponent_team, opponent_version, count(*) AS n FROM picks "
            "GROUP BY round, team, opponent_team, opponent_version"
        )
        return [
            PickCount(int(r["round"]), r["team"], r["opponent_team"], r["opponent_version"], r["n"])
            for r in rows
        ]

    def delete_versions(self, ids: Sequence[str], conn: sqlite3.Connection | None = None) -> None:
        """Delete the ``versions`` rows of ``ids`` (the archive deletes their files)."""
        (conn or self.conn).executemany("DELETE FROM versions WHERE id = ?", [(i,) for i in ids])

    # === slim copies: a run without the weight files its results page does not read ======
    # (spwrap.evaluation.results.slim and storage/archive.py; the versions keep their rows)
    def slim(self) -> SlimRecord | None:
        """What :meth:`mark_slim` recorded (``None``: a full run, every file present)."""
        value = self.meta(SLIM_KEY)
        if value is None:
            return None
        if (
            not isinstance(value, dict)
            or not isinstance(value.get("command"), str)
            or not isinstance(value.get("pruned"), list)
            or not all(isinstance(v, str) for v in value["pruned"])
        ):
            raise RunStateError(
                f"run.db holds a corrupt {SLIM_KEY!r} record in meta ({str(value)[:40]!r}); "
                f"restore run.db from a backup"
            )
        return SlimRecord(value["command"], frozenset(value["pruned"]))

    def mark_slim(self, command: str, pruned: Iterable[str]) -> None:
        """Record that the files of versions ``pruned`` (and every learner checkpoint) were
        removed on purpose, and the sweep command that rebuilds them."""
        with self.transaction() as conn:
            self.set_meta(SLIM_KEY, {"command": command, "pruned": sorted(set(pruned))}, conn)

    def match_keys(self) -> list[str]:
        """The key of every stored match."""
        return [r["key"] for r in self.conn.execute("SELECT key FROM matches ORDER BY key")]

    def upgrade_matches(self) -> int:
        """Rewrite the ``matches`` rows of schema version 1 (whole texts, a dict per
        episode) in version 2's form, and a ``matches`` table with rowids as one without,
        in one transaction: the same matches, episodes and times, a third of the bytes.
        Returns how many rows were rewritten."""
        n = 0
        self._ensure_parts()
        with self.transaction() as conn:
            sql = conn.execute(
                "SELECT sql FROM sqlite_master WHERE type = 'table' AND name = 'matches'"
            ).fetchone()
            if sql is not None and "WITHOUT ROWID" not in sql["sql"].upper():
                stmt = next(s for s in SCHEMA.split(";") if " matches(" in s)
                conn.execute("ALTER TABLE matches RENAME TO matches_rowid")
                conn.execute(stmt)
                conn.execute("INSERT INTO matches SELECT * FROM matches_rowid")
                conn.execute("DROP TABLE matches_rowid")
            for m in self.matches():
                raw = conn.execute(
                    "SELECT players, env FROM matches WHERE key = ?", (m.key,)
                ).fetchone()
                if raw["env"].isdigit() and all(
                    isinstance(p, int) for p in json.loads(raw["players"]).values()
                ):
                    continue
                conn.execute(
                    "UPDATE matches SET players = ?, env = ?, results = ? WHERE key = ?",
                    (*self._encoded(conn, m), m.key),
                )
                n += 1
        return n

    def delete_matches(self, keys: Sequence[str]) -> None:
        """Delete the ``matches`` rows of ``keys``, and the parts no row names any more,
        in one transaction."""
        with self.transaction() as conn:
            conn.executemany("DELETE FROM matches WHERE key = ?", [(k,) for k in keys])
            parts = self._parts()
            if not parts:  # none, or a run of schema version 1 (no match_parts)
                return
            named: set[int] = set()
            for r in conn.execute("SELECT key, players, env FROM matches"):
                named |= _part_ids(r["players"], r["env"], r["key"])
            unnamed = [(i,) for i in parts if i not in named]
            conn.executemany("DELETE FROM match_parts WHERE id = ?", unnamed)

    def delete_training_log(self) -> None:
        """Delete every ``episodes`` and ``picks`` row, in one transaction: the training's
        per-episode log, which a slim copy drops (``metrics.csv`` keeps each phase's
        summary; evaluation and the results page read neither table)."""
        with self.transaction() as conn:
            conn.execute("DELETE FROM episodes")
            conn.execute("DELETE FROM picks")

    def trim_phase_states(self, keep: Collection[str]) -> None:
        """Keep only the keys ``keep`` of every committed phase's state but the last, in one
        transaction: a slim copy's phases need the versions they committed, not the
        learners, pools and ratings that resuming from them would (the last phase keeps
        its whole state)."""
        with self.transaction() as conn:
            rows = conn.execute("SELECT seq, state FROM phases ORDER BY seq").fetchall()
            for row in rows[:-1]:
                state = _loads(row["state"], f"state of phase {row['seq']}")
                kept = {k: v for k, v in state.items() if k in keep}
                conn.execute(
                    "UPDATE phases SET state = ? WHERE seq = ?", (json.dumps(kept), row["seq"])
                )

    def compact(self, journal: Literal["wal", "delete"] | None = None) -> None:
        """Give the pages of deleted rows back to the file system (SQLite's VACUUM); with
        ``journal="delete"`` (a slim copy, kept as data: never trained again), a rollback
        journal instead of the writer's WAL, so that a reader leaves no ``-wal``/``-shm``
        files beside it."""
        if journal is not None:
            self.conn.execute(f"PRAGMA journal_mode={journal.upper()}")
        self.conn.execute("VACUUM")


#: The ``meta`` key of a slim copy's record (:meth:`RunStore.mark_slim`).
SLIM_KEY = "slim"


class SlimRecord(NamedTuple):
    """A slim copy's record: the sweep command that rebuilds the full run, and the versions
    whose weight files were removed (their rows, hashes and cached matches stay)."""

    command: str
    pruned: frozenset[str]


class RunProgress(NamedTuple):
    """How far a run has trained (:meth:`RunStore.progress`)."""

    phases: int
    last_round: int | None
    versions: int
    episodes: int


class PickCount(NamedTuple):
    """How often ``opponent_version`` was picked in ``round`` for a learner of ``team``."""

    round: int
    team: str
    opponent_team: str
    opponent_version: str
    n: int


@dataclass(frozen=True)
class MatchRow:
    """A row of ``matches``: the evaluation cache of one match.

    ``players`` is team -> ``{version, sha256, run, round, idx, population}``; ``results``
    one ``{winner, length, returns}`` dict per episode, in episode order.
    """

    key: str
    players: dict[str, dict[str, Any]]
    env: str
    seed: int
    deterministic: bool
    results: list[dict[str, Any]]
    created_at: str = ""


def _columns(results: Sequence[dict[str, Any]]) -> dict[str, Any] | list[dict[str, Any]]:
    """Episodes as the ``results`` column stores them: column-wise (``{"winner": [...],
    "length": [...], "returns": {team: [...]}}``) when every episode has the same teams'
    returns, else (never written by spwrap's own matches) one dict per episode."""
    teams = sorted(results[0].get("returns", {})) if results else []
    if any(
        sorted(d.get("returns", {})) != teams or set(d) - {"winner", "length", "returns"}
        for d in results
    ):
        return list(results)
    return {
        "winner": [d["winner"] for d in results],
        "length": [d["length"] for d in results],
        "returns": {t: [d["returns"][t] for d in results] for t in teams},
    }


def _episodes(data: Any) -> Any:
    """The episode dicts of a column-wise ``results`` value (anything else as it is)."""
    if not isinstance(data, dict):
        return data
    winners, lengths, returns = data.get("winner"), data.get("length"), data.get("returns")
    if (
        not isinstance(winners, list)
        or not isinstance(lengths, list)
        or len(winners) != len(lengths)
        or not isinstance(returns, dict)
        or not all(isinstance(v, list) and len(v) == len(winners) for v in returns.values())
    ):
        return None
    return [
        {"winner": w, "length": n, "returns": {t: v[i] for t, v in returns.items()}}
        for i, (w, n) in enumerate(zip(winners, lengths, strict=True))
    ]


def _part_text(value: Any, parts: Mapping[int, str], key: str) -> str:
    """A text column of ``matches`` that names a part by id (version 2) or holds the text
    itself (version 1)."""
    if isinstance(value, str) and value.isdigit():
        if int(value) not in parts:
            raise RunStateError(
                f"run.db's match {key[:12]} names part {value}, which match_parts "
                f"lacks: the run database was edited or crafted; restore run.db from a backup"
            )
        return parts[int(value)]
    return str(value)


def _players(text: Any, parts: Mapping[int, str], key: str) -> dict[str, dict[str, Any]]:
    """The ``players`` column of match ``key``: team -> player, each a part id (version 2)
    or the player itself (version 1)."""
    data = _loads(text, f"players of match {key[:12]}")
    if not isinstance(data, dict):
        raise RunStateError(
            f"run.db holds corrupt players of match {key[:12]} ({str(text)[:40]!r}); "
            f"restore run.db from a backup"
        )
    out = {}
    for team, p in data.items():
        if isinstance(p, int) and not isinstance(p, bool):
            p = _loads(_part_text(str(p), parts, key), f"player of match {key[:12]}")
        if not isinstance(p, dict):
            raise RunStateError(
                f"run.db holds a corrupt player {cut(team, 20)} of match {key[:12]} "
                f"({str(p)[:40]!r}); restore run.db from a backup"
            )
        out[str(team)] = p
    return out


def _part_ids(players: Any, env: Any, key: str) -> set[int]:
    """The part ids a ``matches`` row names (none in a version 1 row)."""
    data = _loads(players, f"players of match {key[:12]}")
    ids = {p for p in data.values() if isinstance(p, int)} if isinstance(data, dict) else set()
    if isinstance(env, str) and env.isdigit():
        ids.add(int(env))
    return ids


def _results(text: Any, key: str) -> list[dict[str, Any]]:
    """The ``results`` column of match ``key``: its episode dicts (stored column-wise or, in
    version 1, one dict per episode), or a one-line :class:`RunStateError` when it is
    corrupt."""
    data = _episodes(_loads(text, f"results of match {key[:12]}"))
    if not isinstance(data, list) or not all(
        isinstance(d, dict)
        and "winner" in d
        and isinstance(d.get("length"), int)
        and isinstance(d.get("returns", {}), dict)
        for d in data
    ):
        raise RunStateError(
            f"run.db holds corrupt results of match {key[:12]} (not a list of episodes: "
            f"{str(text)[:40]!r}); restore run.db from a backup, or delete that row"
        )
    return data


def _utc_now() -> str:
    return datetime.now(UTC).isoformat(timespec="microseconds")
