"""The match and its cache: who plays (:class:`Player`), what is played (:class:`MatchSpec`)
and the ``matches`` rows of ``run.db`` that hold the episodes already played.

A match is keyed by what decides its outcome: the sha256 of each team's weights (or of a
reference's identity, :mod:`.references`), the env (pack name, parameters after evaluation
overrides, teams), the seed and whether the policies act deterministically. A match already
played is never played again, and asking for more episodes than are stored plays only the
missing ones (episode ``k`` resets the env with ``seed + k``, so ``n`` episodes are a prefix
of ``n + m``). The SQL lives in :class:`~spwrap.storage.store.RunStore`; this module turns
its rows into outcomes and back.

Example:
    >>> p = Player("prey", "prey-v1", "ab" * 32, "runs/toy")
    >>> len(MatchSpec((p,), episodes=3).key('{"env": "toy"}'))
    64
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from spwrap.evaluation.scoring import EpisodeOutcome
from spwrap.storage.store import MatchRow, RunStore


@dataclass(frozen=True)
class Player:
    """One policy as it plays in a match: a frozen version of a run, or a reference.

    Args:
        team: the team it plays.
        version: the version id (a reference's is ``ref:<name>``).
        sha256: the hash of its weights (a reference's: of its identity).
        run: the run directory whose cache holds its matches.
        round, idx, population: where the version sits in training.
        reference: ``""`` for an archive version, else the reference's name (``random`` or
            a scripted bot of the pack).
    """

    team: str
    version: str
    sha256: str
    run: str
    round: int = 0
    idx: int = 0
    population: int = 0
    reference: str = ""

    @property
    def label(self) -> str:
        return self.version

    def as_dict(self) -> dict[str, Any]:
        """The player as stored in a ``matches`` row."""
        d: dict[str, Any] = {
            "version": self.version,
            "sha256": self.sha256,
            "run": self.run,
            "round": self.round,
            "idx": self.idx,
            "population": self.population,
        }
        if self.reference:
            d["reference"] = self.reference
        return d


@dataclass(frozen=True)
class MatchSpec:
    """What to play: one player per team, ``episodes`` episodes from ``seed``.

    Args:
        players: one :class:`Player` per team of the env.
        episodes: how many episodes.
        seed: episode ``k`` resets the env with ``seed + k``.
        deterministic: the policies act deterministically (final testing, the default).
    """

    players: tuple[Player, ...]
    episodes: int
    seed: int = 0
    deterministic: bool = True

    def key(self, env_fingerprint: str) -> str:
        """The cache key: a sha256 of the players' hashes, the env, seed and determinism."""
        data = {
            "players": {p.team: p.sha256 for p in self.players},
            "env": env_fingerprint,
            "seed": self.seed,
            "deterministic": self.deterministic,
        }
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()

    def player(self, team: str) -> Player:
        for p in self.players:
            if p.team == team:
                return p
        raise KeyError(team)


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
