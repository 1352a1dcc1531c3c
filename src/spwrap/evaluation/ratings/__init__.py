"""Ratings: Elo, online Elo, OpenSkill and a run's ratings over all its matches (:mod:`.elo`),
Nash averaging and alpha-rank of a tournament matrix (:mod:`.matrix`); re-exported here."""

from __future__ import annotations

from spwrap.evaluation.ratings.elo import (
    Game,
    OnlineElo,
    RunRatings,
    SkillRating,
    elo_expected,
    elo_ratings,
    elo_update,
    games_of_run,
    openskill_ratings,
    run_ratings,
)
from spwrap.evaluation.ratings.matrix import (
    NashAverage,
    alpha_rank,
    alpha_rank_single,
    nash_averaging,
    zero_sum_nash,
)

__all__ = [
    "Game",
    "NashAverage",
    "OnlineElo",
    "RunRatings",
    "SkillRating",
    "alpha_rank",
    "alpha_rank_single",
    "elo_expected",
    "elo_ratings",
    "elo_update",
    "games_of_run",
    "nash_averaging",
    "openskill_ratings",
    "run_ratings",
    "zero_sum_nash",
]
