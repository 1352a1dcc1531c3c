"""A learner's finished episodes summed up: their rates (:func:`summarize`, the numbers of
``metrics.csv`` and of a version's metrics) and its wins and games against each opponent
version (:data:`WinStats`, what ``pfsp`` weighs), counted one episode at a time.

An outcome is the ``outcome`` of a finished copy's info (``winner``: a team or ``None`` for a
draw, ``length``, ``returns`` per team, ``opponents``: team -> version id, an ensemble's
members joined by ``&``).

Example:
    >>> o = {"winner": "prey", "length": 10, "returns": {"prey": 1.0}, "opponents": {}}
    >>> summarize([o], "prey")["win_rate"]
    1.0
    >>> summarize([], "prey")["episodes"], summarize([], "prey")["win_rate"]
    (0, None)
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

#: How the pool joins the members of an ensemble into one opponent label.
ENSEMBLE_SEP = "&"
#: A learner's ``(wins, games)`` per opponent team and version id.
WinStats = dict[str, dict[str, tuple[int, int]]]
#: The keys of :func:`summarize`.
SUMMARY_KEYS = ("episodes", "win_rate", "draw_rate", "mean_reward", "mean_ep_length")


def summarize(outcomes: Sequence[Mapping[str, Any]], team: str) -> dict[str, float | None]:
    """``team``'s episodes, its win and draw rates, mean return and mean episode length over
    ``outcomes``. Every key is always there; with no outcome ``episodes`` is 0 and the rates
    are ``None``: nothing was measured (JSON ``null`` in ``run.db``, an empty cell in
    ``metrics.csv``, ``-`` on the console, no point in TensorBoard), never a NaN, which JSON
    cannot hold."""
    if not outcomes:
        return {"episodes": 0} | dict.fromkeys(SUMMARY_KEYS[1:])
    return {
        "episodes": len(outcomes),
        "win_rate": float(np.mean([o["winner"] == team for o in outcomes])),
        "draw_rate": float(np.mean([o["winner"] is None for o in outcomes])),
        "mean_reward": float(np.mean([o["returns"][team] for o in outcomes])),
        "mean_ep_length": float(np.mean([o["length"] for o in outcomes])),
    }


def count_outcome(stats: WinStats, opponents: Mapping[str, Any], won: bool) -> None:
    """One episode more in a learner's wins and games against each opponent version (each
    member of an ensemble counts the episode)."""
    for team, label in opponents.items():
        for vid in str(label).split(ENSEMBLE_SEP):
            wins, games = stats.setdefault(team, {}).get(vid, (0, 0))
            stats[team][vid] = (wins + int(won), games + 1)


def win_stats(episodes: Iterable[tuple[Mapping[str, Any], str | None]], team: str) -> WinStats:
    """The :data:`WinStats` of learner ``team`` over its ``(opponents, winner)`` episodes."""
    stats: WinStats = {}
    for opponents, winner in episodes:
        count_outcome(stats, opponents, winner == team)
    return stats
