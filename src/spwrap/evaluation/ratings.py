"""Ratings: Elo (online during training and over stored matches), OpenSkill, Nash averaging
and alpha-rank.

Elo and OpenSkill rate versions from individual games and assume skill is one number; Nash
averaging (Balduzzi et al. 2018) and alpha-rank (Omidshafiei et al. 2019) rate them from the
tournament matrix and stay meaningful when strategies beat each other in cycles.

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
from scipy.optimize import linprog, minimize
from scipy.special import logsumexp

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


# --- Nash averaging --------------------------------------------------------------------
def _maxent_refine(payoff: np.ndarray, p0: np.ndarray, value: float, tol: float) -> np.ndarray:
    """The maximum-entropy mixture among those that guarantee ``value`` (within ``tol``)."""
    n = len(p0)
    if n == 1:
        return p0

    def neg_entropy(p: np.ndarray) -> float:
        q = np.clip(p, 1e-12, 1.0)
        return float(np.sum(q * np.log(q)))

    def grad(p: np.ndarray) -> np.ndarray:
        return np.log(np.clip(p, 1e-12, 1.0)) + 1.0

    cons = [
        {"type": "eq", "fun": lambda p: np.sum(p) - 1.0, "jac": lambda p: np.ones(n)},
        {"type": "ineq", "fun": lambda p: payoff.T @ p - value + tol, "jac": lambda p: payoff.T},
    ]
    start = 0.5 * p0 + 0.5 / n  # interior start; SLSQP pulls it back onto the polytope
    res = minimize(
        neg_entropy,
        start,
        jac=grad,
        bounds=[(0.0, 1.0)] * n,
        constraints=cons,
        method="SLSQP",
        options={"maxiter": 200, "ftol": 1e-12},
    )
    p = np.clip(res.x, 0.0, None) if res.success else p0
    p = p / p.sum()
    if np.min(payoff.T @ p) < value - 10 * tol:  # refinement failed: keep the LP solution
        return p0
    return p


def zero_sum_nash(
    payoff: np.ndarray, maxent: bool = True, tol: float = 1e-7
) -> tuple[np.ndarray, np.ndarray, float]:
    """A Nash equilibrium ``(p, q, value)`` of the zero-sum game with row payoff ``payoff``.

    The row player mixes with ``p`` and gets ``p @ payoff @ q = value``; the column player
    gets ``-value``. With ``maxent`` the maximum-entropy equilibrium is returned (unique,
    as Nash averaging needs), else the linear program's vertex solution.
    """
    a = np.asarray(payoff, dtype=np.float64)
    if a.ndim != 2 or 0 in a.shape or not np.all(np.isfinite(a)):
        raise ConfigError(f"payoff must be a finite, non-empty 2D matrix, got shape {a.shape}")

    def solve(m: np.ndarray) -> tuple[np.ndarray, float]:
        n_rows, n_cols = m.shape
        # variables p_1..p_n, v; maximise v s.t. (m^T p)_j >= v, sum p = 1, p >= 0
        c = np.zeros(n_rows + 1)
        c[-1] = -1.0
        a_ub = np.hstack([-m.T, np.ones((n_cols, 1))])
        a_eq = np.hstack([np.ones((1, n_rows)), np.zeros((1, 1))])
        res = linprog(
            c,
            A_ub=a_ub,
            b_ub=np.zeros(n_cols),
            A_eq=a_eq,
            b_eq=[1.0],
            bounds=[(0, None)] * n_rows + [(None, None)],
            method="highs",
        )
        assert res.success, res.message
        p = np.clip(res.x[:-1], 0.0, None)
        return p / p.sum(), float(res.x[-1])

    p, value = solve(a)
    q, neg_value = solve(-a.T)
    if maxent:
        p = _maxent_refine(a, p, value, tol)
        q = _maxent_refine(-a.T, q, neg_value, tol)
    return p, q, value


@dataclass
class NashAverage:
    """Nash averaging of a two-team tournament.

    Attributes:
        row_mix, col_mix: the maximum-entropy Nash mixtures over each team's versions.
        row_skill: each row version's payoff against ``col_mix`` (its Nash average).
        col_skill: each column version's payoff against ``row_mix``.
        value: the row team's equilibrium payoff.
    """

    row_mix: np.ndarray
    col_mix: np.ndarray
    row_skill: np.ndarray
    col_skill: np.ndarray
    value: float


def nash_averaging(payoff: np.ndarray) -> NashAverage:
    """Nash averaging of the zero-sum game with row payoff ``payoff`` (e.g. win rate - 0.5).

    For a symmetric game (an antisymmetric ``payoff``, as rock-paper-scissors) the two
    mixtures are equal and ``row_skill`` is Balduzzi's ``A p``.

    Example:
        >>> rps = np.array([[0, -1, 1], [1, 0, -1], [-1, 1, 0]])
        >>> nash_averaging(rps).row_mix.round(3).tolist()
        [0.333, 0.333, 0.333]
    """
    a = np.asarray(payoff, dtype=np.float64)
    p, q, value = zero_sum_nash(a)
    return NashAverage(p, q, a @ q, -(p @ a), value)


# --- alpha-rank ------------------------------------------------------------------------
def _fixation(diffs: np.ndarray, alpha: float) -> float:
    """Fixation probability of a mutant whose fitness minus the resident's is ``diffs[p-1]``
    when ``p`` mutants are present (p = 1 .. m-1)."""
    terms = np.concatenate([[0.0], np.cumsum(-alpha * diffs)])
    return float(np.exp(-logsumexp(terms)))


def _stationary(c: np.ndarray) -> np.ndarray:
    n = len(c)
    a = np.vstack([c.T - np.eye(n), np.ones((1, n))])
    b = np.zeros(n + 1)
    b[-1] = 1.0
    pi = np.linalg.lstsq(a, b, rcond=None)[0]
    pi = np.clip(pi, 0.0, None)
    return pi / pi.sum()


def _check_alpha(alpha: float, m: int) -> None:
    if not alpha > 0:
        raise ConfigError(f"alpha={alpha}: the ranking intensity must be positive")
    if m < 2:
        raise ConfigError(f"population size m={m}: must be at least 2")


def alpha_rank_single(payoff: np.ndarray, alpha: float = 10.0, m: int = 50) -> np.ndarray:
    """Single-population alpha-rank of a symmetric game; ``payoff[s, t]`` is what strategy
    ``s`` gets against ``t``. Returns the stationary mass of each strategy."""
    _check_alpha(alpha, m)
    a = np.asarray(payoff, dtype=np.float64)
    n = len(a)
    if a.shape != (n, n):
        raise ConfigError(f"single-population alpha-rank needs a square matrix, got {a.shape}")
    c = np.zeros((n, n))
    p = np.arange(1, m)
    for s in range(n):
        for t in range(n):
            if s == t:
                continue
            f_mut = ((p - 1) * a[t, t] + (m - p) * a[t, s]) / (m - 1)
            f_res = (p * a[s, t] + (m - p - 1) * a[s, s]) / (m - 1)
            c[s, t] = _fixation(f_mut - f_res, alpha) / (n - 1)
        c[s, s] = 1.0 - c[s].sum()
    return _stationary(c)


def alpha_rank(payoffs: Sequence[np.ndarray], alpha: float = 10.0, m: int = 50) -> list[np.ndarray]:
    """Multi-population alpha-rank.

    Args:
        payoffs: for each population k, an array over strategy profiles (one axis per
            population) holding the payoff of population k.
        alpha: ranking intensity.
        m: population size.

    Returns:
        For each population, the stationary mass of each of its strategies (the marginals of
        the stationary distribution over profiles).
    """
    _check_alpha(alpha, m)
    tables = [np.asarray(t, dtype=np.float64) for t in payoffs]
    shape = tables[0].shape
    if len(shape) != len(tables) or any(t.shape != shape for t in tables):
        raise ConfigError(
            f"alpha-rank needs one payoff table per population, each with one "
            f"axis per population; got shapes {[t.shape for t in tables]}"
        )
    profiles = list(np.ndindex(*shape))
    index = {pr: i for i, pr in enumerate(profiles)}
    eta = 1.0 / sum(n - 1 for n in shape) if sum(n - 1 for n in shape) else 1.0
    c = np.zeros((len(profiles), len(profiles)))
    for i, pr in enumerate(profiles):
        for k, n_k in enumerate(shape):
            for s in range(n_k):
                if s == pr[k]:
                    continue
                to = pr[:k] + (s,) + pr[k + 1 :]
                diff = tables[k][to] - tables[k][pr]
                c[i, index[to]] = eta * _fixation(np.full(m - 1, diff), alpha)
        c[i, i] = 1.0 - c[i].sum()
    pi = _stationary(c)
    marginals = []
    for k, n_k in enumerate(shape):
        mk = np.zeros(n_k)
        for i, pr in enumerate(profiles):
            mk[pr[k]] += pi[i]
        marginals.append(mk)
    return marginals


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
    from spwrap.evaluation.cache import all_matches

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
