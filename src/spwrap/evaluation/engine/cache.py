"""The match cache: the ``matches`` rows of ``run.db`` that hold the episodes already played
(the match's value types are in :mod:`.match_types`).

A match is keyed by what decides its outcome: the sha256 of each team's weights (or of a
reference's identity, :mod:`.references`), the env (pack name, parameters after evaluation
overrides, teams), the seed and whether the policies act deterministically. A match already
played is never played again, and asking for more episodes than are stored plays only the
missing ones (episode ``k`` resets the env with ``seed + k``, so ``n`` episodes are a prefix
of ``n + m``). The SQL lives in :class:`~spwrap.storage.store.RunStore`; this module turns
its rows into outcomes and back.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from spwrap.evaluation.engine.match_types import EpisodeOutcome, MatchSpec
from spwrap.storage.store import MatchRow, RunStore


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
