"""Ratings from a tournament matrix: Nash averaging and alpha-rank.

Elo and OpenSkill (:mod:`.ratings`) rate versions from individual games and assume skill is
one number; Nash averaging (Balduzzi et al. 2018) and alpha-rank (Omidshafiei et al. 2019)
rate them from the tournament matrix and stay meaningful when strategies beat each other in
cycles. :func:`~.ratings.run_ratings` applies both to each of a run's tournament matrices.

- :func:`zero_sum_nash`: a Nash equilibrium of a zero-sum game (a linear program by scipy's
  HiGHS, then the maximum-entropy point of the optimal set); :func:`nash_averaging` and
  :class:`NashAverage`, each version's mass and its Nash average.
- :func:`alpha_rank` (several populations) and :func:`alpha_rank_single` (one): the
  stationary mass of each strategy.

Example:
    >>> rps = np.array([[0, -1, 1], [1, 0, -1], [-1, 1, 0]])
    >>> alpha_rank_single(rps).round(3).tolist()
    [0.333, 0.333, 0.333]
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog, minimize
from scipy.special import logsumexp

from spwrap.errors import ConfigError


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
