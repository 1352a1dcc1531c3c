"""The match's value types: who plays (:class:`Player`), what is played (:class:`MatchSpec`),
what one episode came to (:class:`EpisodeOutcome`) and what the match came to
(:class:`MatchResult`). A leaf: the cache (:mod:`.cache`), the scoring (:mod:`.scoring`), the
runners and the measures all use these and none of them is imported here.

Example:
    >>> p = Player("prey", "prey-v1", "ab" * 32, "runs/toy")
    >>> len(MatchSpec((p,), episodes=3).key('{"env": "toy"}'))
    64
    >>> r = MatchResult(None, [EpisodeOutcome("prey", 1000), EpisodeOutcome(None, 1000)])
    >>> r.score("prey"), r.win_rate("prey")
    (0.75, 0.5)
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np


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


@dataclass(frozen=True)
class EpisodeOutcome:
    """One finished evaluation episode: the winner team (None for a draw), length, returns."""

    winner: str | None
    length: int
    returns: dict[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {"winner": self.winner, "length": self.length, "returns": self.returns}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> EpisodeOutcome:
        return cls(d["winner"], int(d["length"]), dict(d.get("returns") or {}))


@dataclass
class MatchResult:
    """The outcomes of a match and how many of its episodes were played now (not cached)."""

    spec: MatchSpec | None
    outcomes: list[EpisodeOutcome]
    played: int = 0

    def win_rate(self, team: str) -> float:
        return float(np.mean([o.winner == team for o in self.outcomes]))

    def draw_rate(self) -> float:
        return float(np.mean([o.winner is None for o in self.outcomes]))

    def score(self, team: str) -> float:
        """Win rate of ``team`` with draws counted as half a win, in [0, 1]."""
        return float(
            np.mean(
                [
                    1.0 if o.winner == team else 0.5 if o.winner is None else 0.0
                    for o in self.outcomes
                ]
            )
        )

    def mean_length(self) -> float:
        return float(np.mean([o.length for o in self.outcomes]))

    def all_identical(self) -> bool:
        """Every episode came out the same (winner, length and returns): with more than one
        episode, the episodes of this match told nothing the first did not."""
        return len(self.outcomes) > 1 and all(o == self.outcomes[0] for o in self.outcomes)
