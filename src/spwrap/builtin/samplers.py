"""The built-in sampler catalog (design.md "Samplers", thesis 3.2), a plugin like any other.

``latest``, ``uniform``, ``delta_uniform``, ``cyclic``, ``reverse_cyclic``, ``gauss``,
``pfsp``, ``competitive``, and over a base sampler ``ensemble`` and ``population``; every
one also mixes in the newest version (``latest_ratio``) and the env pack's scripted bots
(``scripted``, ``scripted_ratio``: the pool plays them, see :mod:`spwrap.policies.pool`). They
register through ``spwrap_register_samplers``, the hook a third-party package uses
(``DEFAULT_PLUGINS`` in :mod:`spwrap.plugins.registry`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from pydantic import Field, field_validator

from spwrap.plugins.hookspecs import hookimpl
from spwrap.plugins.sampler import Meta, MetaParams, Sampler, SamplerParams, SamplerSpec
from spwrap.storage.store import VersionInfo


class Weighted(Sampler):
    """A sampler that draws one version with probability proportional to its weight
    (:meth:`weights`; uniform where no weight is positive)."""

    def weights(self, versions: Sequence[VersionInfo]) -> np.ndarray:
        """One weight >= 0 per version of ``versions`` (training order)."""
        raise NotImplementedError

    def choose(
        self, versions: Sequence[VersionInfo], rng: np.random.Generator
    ) -> list[VersionInfo]:
        w = np.asarray(self.weights(versions), dtype=np.float64)
        total = w.sum()
        if not np.isfinite(total) or total <= 0.0:
            return [versions[int(rng.integers(len(versions)))]]
        return [versions[int(rng.choice(len(versions), p=w / total))]]


class Latest(Sampler):
    """The naive algorithm (thesis 3.2.2): always the newest version."""

    def choose(
        self, versions: Sequence[VersionInfo], rng: np.random.Generator
    ) -> list[VersionInfo]:
        return [versions[-1]]


class Uniform(Sampler):
    """The standard algorithm (Bansal et al. 2017, thesis 3.2.3): uniform over all versions."""

    def choose(
        self, versions: Sequence[VersionInfo], rng: np.random.Generator
    ) -> list[VersionInfo]:
        return [versions[int(rng.integers(len(versions)))]]


class DeltaParams(SamplerParams):
    delta: int | float = Field(
        default=10,
        description="an int k: the newest k versions; a float in (0, 1]: the newest fraction",
    )

    @field_validator("delta")
    @classmethod
    def _check_delta(cls, v: int | float) -> int | float:
        if isinstance(v, bool):
            raise ValueError("delta must be a number")
        if isinstance(v, int) and v < 1:
            raise ValueError("an int delta must be >= 1 (the newest k versions)")
        if isinstance(v, float) and not 0.0 < v <= 1.0:
            raise ValueError("a float delta must be in (0, 1] (the newest fraction)")
        return v


def delta_window(n: int, delta: int | float) -> int:
    """How many of the newest of ``n`` versions a delta admits (at least 1)."""
    k = delta if isinstance(delta, int) else math.ceil(delta * n)
    return max(1, min(n, int(k)))


class DeltaUniform(Sampler):
    """delta-limit uniform (Hernandez et al. 2019, thesis 3.2.4): uniform over the newest
    ``delta`` versions, or the newest fraction ``delta`` of the archive."""

    Params = DeltaParams
    params: DeltaParams

    def __init__(self, params: DeltaParams | None = None, scale: int = 1) -> None:
        super().__init__(params)
        self.scale = scale  # the population method widens an int window to delta x P

    def choose(
        self, versions: Sequence[VersionInfo], rng: np.random.Generator
    ) -> list[VersionInfo]:
        delta = self.params.delta
        if isinstance(delta, int):
            delta *= self.scale
        window = versions[len(versions) - delta_window(len(versions), delta) :]
        return [window[int(rng.integers(len(window)))]]


class Cyclic(Sampler):
    """The cyclic algorithm (thesis 3.2.5): the archive in order, one step per switch."""

    reverse = False

    def __init__(self, params: SamplerParams | None = None) -> None:
        super().__init__(params)
        self.position = 0

    def choose(
        self, versions: Sequence[VersionInfo], rng: np.random.Generator
    ) -> list[VersionInfo]:
        i = self.position % len(versions)
        self.position += 1
        return [versions[len(versions) - 1 - i] if self.reverse else versions[i]]

    def state_dict(self) -> dict[str, Any]:
        return {"position": self.position}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.position = int(state.get("position", 0))


class ReverseCyclic(Cyclic):
    """Cyclic, newest first: the newest version, then the one before, ..., then again."""

    reverse = True


class GaussParams(SamplerParams):
    mean: float = Field(
        default=1.0,
        ge=0.0,
        le=1.0,
        description="centre as a quantile of the archive (1.0 = the newest)",
    )
    sigma: float = Field(
        default=0.2, ge=0.0, description="std as a fraction of the archive's length"
    )


def gauss_weights(n: int, mean: float, sigma: float) -> np.ndarray:
    """Discretised normal over version indices 0..n-1 (all mass on the nearest index as
    sigma -> 0)."""
    centre = mean * (n - 1)
    sd = sigma * n
    idx = np.arange(n, dtype=np.float64)
    if sd < 1e-9:
        w = np.zeros(n)
        w[round(centre)] = 1.0
        return w
    w = np.exp(-0.5 * ((idx - centre) / sd) ** 2)
    return w / w.sum()


class Gauss(Weighted):
    """Gauss-prob (thesis 3.2.6): a discretised normal over the version index."""

    Params = GaussParams
    params: GaussParams

    def weights(self, versions: Sequence[VersionInfo]) -> np.ndarray:
        return gauss_weights(len(versions), self.params.mean, self.params.sigma)


class PFSPParams(SamplerParams):
    weighting: Literal["hard", "var", "linear"] = Field(
        default="hard",
        description="hard: (1-x)^p, var: x(1-x), linear: 1-x; x = learner's win rate",
    )
    p: float = Field(default=2.0, gt=0.0, description="exponent of the hard weighting")
    prior_wins: float = Field(default=0.5, ge=0.0, description="prior wins added to every version")
    prior_games: float = Field(
        default=1.0, gt=0.0, description="prior games added to every version"
    )


def pfsp_weights(x: np.ndarray, weighting: str, p: float) -> np.ndarray:
    """AlphaStar's prioritised fictitious self-play weights for win rates ``x``."""
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    if weighting == "hard":
        return (1.0 - x) ** p
    if weighting == "var":
        return x * (1.0 - x)
    return 1.0 - x


class PFSP(Weighted):
    """Prioritised fictitious self-play (AlphaStar): versions the learner beats less often
    are drawn more often. Win rates come from the run's episodes, with a prior."""

    Params = PFSPParams
    params: PFSPParams

    def weights(self, versions: Sequence[VersionInfo]) -> np.ndarray:
        p = self.params
        stats = self.context.win_stats() if self.context else {}
        x = np.array(
            [
                (stats.get(v.id, (0, 0))[0] + p.prior_wins)
                / (stats.get(v.id, (0, 0))[1] + p.prior_games)
                for v in versions
            ]
        )
        return pfsp_weights(x, p.weighting, p.p)


class CompetitiveParams(SamplerParams):
    eval_every: int = Field(default=1, ge=1, description="rounds between online tournaments")
    eval_episodes: int = Field(default=3, ge=1, description="episodes against each version")
    floor: float = Field(default=0.05, ge=0.0, description="weight every version keeps")


class Competitive(Weighted):
    """Competitive-based (thesis 3.2.9): an online master tournament every ``eval_every``
    rounds plays the current learner against the archive; versions are then drawn in
    proportion to how hard they are to beat (1 - the learner's win rate, plus a floor)."""

    Params = CompetitiveParams
    params: CompetitiveParams

    def __init__(self, params: CompetitiveParams | None = None) -> None:
        super().__init__(params)
        self.scores: dict[str, float] = {}
        self.evaluated_round = -(10**9)

    def prepare(self, round: int, versions: Sequence[VersionInfo]) -> None:
        """Called by the pool at each phase start: refresh the tournament when it is due."""
        p = self.params
        due = round - self.evaluated_round >= p.eval_every or any(
            v.id not in self.scores for v in versions
        )
        if self.context is None or not due:
            return
        stale = [
            v
            for v in versions
            if v.id not in self.scores or round - self.evaluated_round >= p.eval_every
        ]
        if stale:
            self.scores.update(self.context.evaluate([v.id for v in stale], p.eval_episodes))
        if round - self.evaluated_round >= p.eval_every:
            self.evaluated_round = round

    def weights(self, versions: Sequence[VersionInfo]) -> np.ndarray:
        return np.array([1.0 - self.scores.get(v.id, 0.5) + self.params.floor for v in versions])

    def state_dict(self) -> dict[str, Any]:
        return {"scores": dict(self.scores), "evaluated_round": self.evaluated_round}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.scores = {k: float(v) for k, v in state.get("scores", {}).items()}
        self.evaluated_round = int(state.get("evaluated_round", -(10**9)))


class EnsembleParams(MetaParams):
    k: int = Field(default=3, ge=1, description="versions that act together")


class PopulationParams(MetaParams):
    population_size: int = Field(
        default=5,
        ge=1,
        description="learners per team (unless the run's population_size says otherwise)",
    )


class Ensemble(Meta):
    """Ensemble-based (thesis 3.2.8): ``k`` versions drawn by the base sampler act together
    (mean action for Box, mean action probabilities for Discrete)."""

    Params = EnsembleParams
    params: EnsembleParams

    def choose(
        self, versions: Sequence[VersionInfo], rng: np.random.Generator
    ) -> list[VersionInfo]:
        return [self.base.pick(versions, rng)[0] for _ in range(self.params.k)]


class Population(Meta):
    """Population-archive (thesis 3.2.7): P learners per team share one archive; the base
    sampler draws over every population's versions (an int delta window becomes delta x P)."""

    Params = PopulationParams
    params: PopulationParams

    def __init__(self, params: PopulationParams, base: Sampler) -> None:
        super().__init__(params, base)
        if isinstance(base, DeltaUniform):  # an int window covers every population's
            base.scale = params.population_size

    def choose(
        self, versions: Sequence[VersionInfo], rng: np.random.Generator
    ) -> list[VersionInfo]:
        return self.base.pick(versions, rng)


BUILTIN_SAMPLERS = [
    SamplerSpec("latest", Latest, doc=Latest.__doc__ or ""),
    SamplerSpec("uniform", Uniform, doc=Uniform.__doc__ or ""),
    SamplerSpec("delta_uniform", DeltaUniform, DeltaParams, doc=DeltaUniform.__doc__ or ""),
    SamplerSpec("cyclic", Cyclic, doc=Cyclic.__doc__ or ""),
    SamplerSpec("reverse_cyclic", ReverseCyclic, doc=ReverseCyclic.__doc__ or ""),
    SamplerSpec("gauss", Gauss, GaussParams, doc=Gauss.__doc__ or ""),
    SamplerSpec("pfsp", PFSP, PFSPParams, doc=PFSP.__doc__ or ""),
    SamplerSpec("competitive", Competitive, CompetitiveParams, doc=Competitive.__doc__ or ""),
    SamplerSpec("ensemble", Ensemble, EnsembleParams, doc=Ensemble.__doc__ or ""),
    SamplerSpec("population", Population, PopulationParams, doc=Population.__doc__ or ""),
]


@hookimpl
def spwrap_register_samplers() -> list[SamplerSpec]:
    return list(BUILTIN_SAMPLERS)
