"""The match cache: the ``matches`` rows of ``run.db`` that hold the episodes already played
(the match's value types are in :mod:`.match_types`).

A match is keyed by what decides its outcome: the sha256 of each team's weights (or of a
reference's identity, :mod:`.references`), the env (pack name, parameters after evaluation
overrides, teams), the seed and whether the policies act deterministically. A match already
played is never played again, and asking for more episodes than are stored plays only the
missing ones (episode ``k`` resets the env with ``seed + k``, so ``n`` episodes are a prefix
of ``n + m``). The SQL lives in :class:`~spwrap.storage.store.RunStore`; this module turns
its rows into outcomes and back.

:func:`recording` notes what an evaluation read: the keys it looked up and the versions
whose weights it loaded (a results page's slim copy keeps just those,
:mod:`spwrap.evaluation.results.slim`).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from spwrap.evaluation.engine.match_types import EpisodeOutcome, MatchSpec
from spwrap.storage.store import MatchRow, RunStore


@dataclass
class ReadLog:
    """What the evaluations inside :func:`recording` read, in this process: each lookup of
    a match (its key and the ``run.db`` files it was looked up in: a match is read from
    the cache of every run that owns one of its players), and ``(run dir, version id)`` of
    every version whose weights were loaded to play."""

    lookups: set[tuple[str, tuple[str, ...]]] = field(default_factory=set)
    versions: set[tuple[str, str]] = field(default_factory=set)


_LOGS: list[ReadLog] = []


@contextmanager
def recording() -> Iterator[ReadLog]:
    """Note, in the :class:`ReadLog` it yields, every cache lookup and version load made
    inside (they may nest)."""
    log = ReadLog()
    _LOGS.append(log)
    try:
        yield log
    finally:
        _LOGS.remove(log)


def note_version(run_dir: str, version: str) -> None:
    """A version's weights were loaded to play (noted by every open :func:`recording`)."""
    for log in _LOGS:
        log.versions.add((run_dir, version))


def best_stored(stores: Sequence[RunStore], key: str) -> list[EpisodeOutcome]:
    """The most episodes of match ``key`` that any of ``stores`` (the caches of the runs
    that own its players) holds (none: an empty list)."""
    for log in _LOGS:
        log.lookups.add((key, tuple(str(s.path.resolve()) for s in stores)))
    best: list[EpisodeOutcome] = []
    for store in stores:
        got = stored_results(store, key)
        if len(got) > len(best):
            best = got
    return best


def stored_results(store: RunStore, key: str) -> list[EpisodeOutcome]:
    """The episodes of match ``key`` in the cache of ``store`` (none: an empty list)."""
    return [EpisodeOutcome.from_dict(d) for d in store.match_results(key) or []]


def save_results(
    store: RunStore,
    env_fingerprint: str,
    rows: Sequence[tuple[str, MatchSpec, Sequence[EpisodeOutcome]]],
) -> None:
    """Insert or extend match rows ``(key, spec, all outcomes)``, in one transaction."""
    store.save_matches(
        [
            MatchRow(
                key,
                {p.team: p.as_dict() for p in spec.players},
                env_fingerprint,
                spec.seed,
                spec.deterministic,
                [o.as_dict() for o in outcomes],
            )
            for key, spec, outcomes in rows
        ]
    )


@dataclass
class StoredMatch:
    """A row of the ``matches`` table, its episodes as outcomes."""

    players: dict[str, dict[str, Any]]
    env: str
    seed: int
    deterministic: bool
    outcomes: list[EpisodeOutcome]
    created_at: str


def all_matches(store: RunStore) -> list[StoredMatch]:
    """Every stored match of a run, oldest first."""
    return [
        StoredMatch(
            m.players,
            m.env,
            m.seed,
            m.deterministic,
            [EpisodeOutcome.from_dict(d) for d in m.results],
            m.created_at,
        )
        for m in store.matches()
    ]
