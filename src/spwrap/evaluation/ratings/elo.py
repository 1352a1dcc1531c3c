"""Ratings: Elo (online during training and over stored matches) and OpenSkill, and every
rating of a run.

Elo and OpenSkill rate versions from individual games and assume skill is one number; Nash
averaging and alpha-rank (:mod:`.matrix`) rate them from the tournament matrix and
stay meaningful when strategies beat each other in cycles. :func:`run_ratings` gives all four
of a run's versions (:class:`RunRatings`).

Example:
    >>> elo = elo_ratings([("a", "b", 1.0), ("a", "b", 1.0)], k=32)
    >>> round(elo["a"] - elo["b"], 1)
    61.1
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from spwrap.errors import ConfigError

#: A game between two rated players: ``(a, b, score of a)`` with 1 win, 0.5 draw, 0 loss.
Game = tuple[str, str, float]


# --- Elo ---------------------------------------------------------------------------------
def elo_expected(ra: float, rb: float) -> float:
    """Expected score of a player rated ``ra`` against one rated ``rb``."""
    return 1.0 / (1.0 + 10.0 ** ((rb - ra) / 400.0))


def elo_update(ra: float, rb: float, score_a: float, k: float) -> tuple[float, float]:
    """Both ratings after one game in which ``a`` scored ``score_a`` (1, 0.5 or 0)."""
    delta = k * (score_a - elo_expected(ra, rb))
    return ra + delta, rb - delta


def elo_ratings(
    games: Iterable[Game], k: float = 16.0, initial: float = 1000.0
) -> dict[str, float]:
    """Sequential Elo over ``games`` in the order given; every player starts at ``initial``."""
    _check_k(k)
    ratings: dict[str, float] = {}
    for a, b, s in games:
        ra, rb = ratings.setdefault(a, initial), ratings.setdefault(b, initial)
        ratings[a], ratings[b] = elo_update(ra, rb, s, k)
    return ratings


def _check_k(k: float) -> None:
    if not k > 0:
        raise ConfigError(f"elo k={k}: must be a positive number (16 or 32 are usual)")


class OnlineElo:
    """Elo of the learners during training.

    Every learner (``"<team>-p<population>"``) and every saved version has a rating. A new
    version starts from the rating its learner has when it is saved; after each training
    episode the learner and the version it played update as in one Elo game (the version's
    rating moves too unless ``update_opponents=False``).

    Args:
        k: the Elo K factor.
        initial: rating of a learner (and of the initial versions) at the start.
        update_opponents: also move the opponent version's rating after a game.

    Example:
        >>> elo = OnlineElo(k=32)
        >>> elo.add_version("predator-p0", "predator-p0-v0000")
        >>> elo.add_version("prey-p0", "prey-p0-v0000")
        >>> elo.record("predator-p0", "prey-p0-v0000", 1.0)
        >>> elo.rating("predator-p0")
        1016.0
    """

    def __init__(
        self, k: float = 16.0, initial: float = 1000.0, update_opponents: bool = True
    ) -> None:
        _check_k(k)
        self.k = float(k)
        self.initial = float(initial)
        self.update_opponents = update_opponents
        self.learners: dict[str, float] = {}
        self.versions: dict[str, float] = {}

    def rating(self, learner: str) -> float:
        """The current rating of a learner."""
        return self.learners.setdefault(learner, self.initial)

    def version_rating(self, version: str) -> float:
        return self.versions.get(version, self.initial)

    def add_version(self, learner: str, version: str) -> None:
        """A version was saved from ``learner``: it starts from the learner's rating."""
        self.versions[version] = self.rating(learner)

    def record(self, learner: str, opponent_version: str, score: float) -> None:
        """One finished episode: ``score`` of the learner (1 win, 0.5 draw, 0 loss)."""
        if not 0.0 <= score <= 1.0:
            raise ValueError(f"score must be in [0, 1], got {score}")
        ra, rb = self.rating(learner), self.version_rating(opponent_version)
        ra2, rb2 = elo_update(ra, rb, score, self.k)
        self.learners[learner] = ra2
        if self.update_opponents:
            self.versions[opponent_version] = rb2

    def record_outcome(
        self, learner: str, team: str, opponents: dict[str, str], winner: str | None, sep: str = "&"
    ) -> None:
        """One finished episode as the trainer sees it: the learner of ``team`` against
        ``opponents`` (team -> version label, as in the ``episodes`` table), won by ``winner``
        (None: a draw). With several opponent teams, each counts as one game. An ensemble
        label (``"v1&v2"``) plays with the mean rating of its members, and each member moves
        by the whole update; a scripted bot's label is rated like a version."""
        score = 0.5 if winner is None else 1.0 if winner == team else 0.0
        for label in opponents.values():
            members = label.split(sep) if sep else [label]
            if len(members) == 1:
                self.record(learner, label, score)
                continue
            ra = self.rating(learner)
            rb = sum(self.version_rating(v) for v in members) / len(members)
            ra2, rb2 = elo_update(ra, rb, score, self.k)
            self.learners[learner] = ra2
            if self.update_opponents:
                for v in members:
                    self.versions[v] = self.version_rating(v) + (rb2 - rb)

    def state_dict(self) -> dict[str, Any]:
        return {
            "k": self.k,
            "initial": self.initial,
            "learners": dict(self.learners),
            "versions": dict(self.versions),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learners = {k: float(v) for k, v in state.get("learners", {}).items()}
        self.versions = {k: float(v) for k, v in state.get("versions", {}).items()}


# --- OpenSkill -------------------------------------------------------------------------
@dataclass(frozen=True)
class SkillRating:
    mu: float
    sigma: float

    @property
    def ordinal(self) -> float:
        """The conservative skill ``mu - 3 sigma`` used to rank."""
        return self.mu - 3.0 * self.sigma


def openskill_ratings(games: Iterable[Game], model: str = "PlackettLuce") -> dict[str, SkillRating]:
    """OpenSkill ratings (the ``openskill`` library) of every player of ``games``."""
    from openskill import models

    try:
        m = getattr(models, model)()
    except AttributeError:
        names = [n for n in models.__all__ if n[0].isupper()] if hasattr(models, "__all__") else []
        raise ConfigError(
            f"unknown openskill model {model!r}; available: " + ", ".join(names or ["PlackettLuce"])
        ) from None
    ratings: dict[str, Any] = {}
    for a, b, s in games:
        ra = ratings.get(a) or m.rating(name=a)
        rb = ratings.get(b) or m.rating(name=b)
        ranks = [0, 0] if s == 0.5 else [0, 1] if s > 0.5 else [1, 0]
        [[ra], [rb]] = m.rate([[ra], [rb]], ranks=ranks)
        ratings[a], ratings[b] = ra, rb
    return {n: SkillRating(float(r.mu), float(r.sigma)) for n, r in ratings.items()}


# --- ratings of a run ------------------------------------------------------------------
@dataclass
class RunRatings:
    """Every rating of a run's versions.

    Attributes:
        elo: version id -> Elo over all stored matches (episodes in the order played).
        openskill: version id -> OpenSkill rating.
        nash: per tournament matrix ``"A_vs_B"``: version id -> Nash mixture mass, and
            ``skill``: version id -> Nash average (payoff against the other team's mixture).
        alpha_rank: per tournament matrix: version id -> alpha-rank mass.
        games: how many games (episode x team pair) the Elo and OpenSkill ratings saw.
    """

    elo: dict[str, float]
    openskill: dict[str, SkillRating]
    nash: dict[str, dict[str, dict[str, float]]]
    alpha_rank: dict[str, dict[str, float]]
    games: int

    def as_dict(self) -> dict[str, Any]:
        return {
            "elo": self.elo,
            "games": self.games,
            "openskill": {
                k: {"mu": v.mu, "sigma": v.sigma, "ordinal": v.ordinal}
                for k, v in self.openskill.items()
            },
            "nash": self.nash,
            "alpha_rank": self.alpha_rank,
        }


def games_of_run(run: Any) -> list[Game]:
    """One game per stored episode and pair of teams, among versions of ``run`` only."""
    from spwrap.evaluation.engine.cache import all_matches

    own = {v.id: v.sha256 for t in run.teams for v in run.versions(t)}
    games: list[Game] = []
    for m in all_matches(run.store):
        if any(own.get(p["version"]) != p["sha256"] for p in m.players.values()):
            continue  # a crosstest match with another run's version
        teams = [t for t in run.teams if t in m.players]
        for o in m.outcomes:
            for x in range(len(teams)):
                for y in range(x + 1, len(teams)):
                    ta, tb = teams[x], teams[y]
                    s = 0.5 if o.winner not in (ta, tb) else 1.0 if o.winner == ta else 0.0
                    games.append((m.players[ta]["version"], m.players[tb]["version"], s))
    return games


def run_ratings(
    run: Any, matrices: Sequence[Any] = (), k: float = 16.0, alpha: float = 10.0
) -> RunRatings:
    """Elo and OpenSkill over every stored match of ``run``; Nash averaging and alpha-rank
    of each tournament matrix (payoff: team A's performance P - 0.5, zero-sum)."""
    # here, not at the top: the trainer imports this module for OnlineElo, and scipy's
    # optimizer would add a quarter of a second to every training process's start
    from spwrap.evaluation.ratings.matrix import alpha_rank, nash_averaging

    games = games_of_run(run)
    nash: dict[str, dict[str, dict[str, float]]] = {}
    ar: dict[str, dict[str, float]] = {}
    for m in matrices:
        perf = np.nan_to_num(m.perf, nan=0.5)
        name = f"{m.teams[0]}_vs_{m.teams[1]}"
        na = nash_averaging(perf - 0.5)
        a_ids, b_ids = [p.version for p in m.a], [p.version for p in m.b]
        nash[name] = {
            "mass": dict(zip(a_ids, na.row_mix.tolist())) | dict(zip(b_ids, na.col_mix.tolist())),
            "skill": dict(zip(a_ids, na.row_skill.tolist()))
            | dict(zip(b_ids, na.col_skill.tolist())),
            "value": {m.teams[0]: na.value, m.teams[1]: -na.value},
        }
        ma, mb = alpha_rank([perf, 1.0 - perf], alpha=alpha)
        ar[name] = dict(zip(a_ids, ma.tolist())) | dict(zip(b_ids, mb.tolist()))
    return RunRatings(elo_ratings(games, k=k), openskill_ratings(games), nash, ar, len(games))
