"""Opponent samplers: which archived version plays an opponent team next.

A sampler gets a read-only, oldest-first sequence of one team's versions and a seeded
generator and returns the version(s) to play (one, or ``k`` for an ensemble). Its state
(for example a cyclic position) is saved with the run through ``state_dict``.

Register a sampler from a plugin::

    @hookimpl
    def spwrap_register_samplers():
        return [SamplerSpec("newest_two", NewestTwo, doc="uniform over the 2 newest")]
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal, Protocol

import numpy as np
from pydantic import ConfigDict, Field, field_validator

from spwrap.errors import PluginError
from spwrap.hookspecs import hookimpl
from spwrap.params import PluginParams
from spwrap.storage.store import VersionInfo


class SamplerParams(PluginParams):
    """Parameters every sampler takes."""

    latest_ratio: float = Field(
        0.0,
        ge=0.0,
        le=1.0,
        description="probability of playing the newest version instead of the sampler's pick "
        "(ML-Agents' play_against_latest_model_ratio)",
    )
    scripted: list[str] = Field(
        default_factory=list, description="names of the env pack's scripted bots to mix in"
    )
    scripted_ratio: float = Field(
        0.0, ge=0.0, le=1.0, description="probability of playing one of the scripted bots"
    )

    @field_validator("scripted", mode="before")
    @classmethod
    def _split(cls, v: Any) -> Any:
        return [x.strip() for x in v.split(",") if x.strip()] if isinstance(v, str) else v


class SamplerContext(Protocol):
    """What a sampler may ask of the run (given by the opponent pool)."""

    learner_team: str
    opponent_team: str
    population: int

    def win_stats(self) -> dict[str, tuple[int, int]]:
        """Opponent version id -> (learner wins, games) over the run's committed episodes."""
        ...

    def evaluate(self, version_ids: Sequence[str], episodes: int) -> dict[str, float]:
        """Play the current learner against each version; version id -> learner win rate."""
        ...


class Sampler:
    """Base class: subclass and implement :meth:`choose` (and the state methods if stateful)."""

    Params: type[SamplerParams] = SamplerParams

    def __init__(self, params: SamplerParams | None = None) -> None:
        self.params = params if params is not None else self.Params()
        self.context: SamplerContext | None = None

    def bind(self, context: SamplerContext) -> None:
        """Give the sampler access to the run (win rates, evaluation); called by the pool."""
        self.context = context

    def prepare(self, round: int, versions: Sequence[VersionInfo]) -> None:
        """Called at the start of each training phase, before its picks."""

    def pick(self, versions: Sequence[VersionInfo], rng: np.random.Generator) -> list[VersionInfo]:
        """The version(s) to play, from ``versions`` (oldest first, never empty)."""
        if not versions:
            raise ValueError("a sampler needs at least one version to pick from")
        ratio = self.params.latest_ratio
        if ratio > 0.0 and rng.random() < ratio:
            return [versions[-1]]
        return self.choose(versions, rng)

    def choose(
        self, versions: Sequence[VersionInfo], rng: np.random.Generator
    ) -> list[VersionInfo]:
        raise NotImplementedError

    def state_dict(self) -> dict[str, Any]:
        """JSON-able state to save with the run."""
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned."""


#: Where a sampler over a base sampler finds its base: a name -> spec lookup, the
#: ``Registry.sampler`` of the registry the spec was registered in.
SamplerLookup = Callable[[str], "SamplerSpec"]


@dataclass(frozen=True)
class SamplerSpec:
    """A registered sampler: ``sampler=<name>`` selects it, ``sampler.<param>=...`` sets it.

    Args:
        name: what a user types after ``sampler=``.
        factory: builds the sampler: ``factory(params)``, or, when ``Params`` is a
            :class:`MetaParams` (a sampler over a base sampler, as ``ensemble``),
            ``factory(params, base)`` with ``base`` the base sampler already built.
        Params: the parameter model.
        doc: one paragraph for ``spwrap plugins`` and the docs.
        samplers: the lookup the base sampler of a :class:`MetaParams` sampler is found in;
            the registry sets it to its own (:meth:`bound`), so a base from any plugin of
            that registry works. Not part of the spec's identity.
    """

    name: str
    factory: Callable[..., Sampler]
    Params: type[SamplerParams] = SamplerParams
    doc: str = ""
    samplers: SamplerLookup | None = field(default=None, compare=False, repr=False)

    def bound(self, samplers: SamplerLookup) -> SamplerSpec:
        """This spec, finding base samplers in ``samplers`` (called by the registry)."""
        return replace(self, samplers=samplers)

    def params(self, params: SamplerParams | dict[str, Any] | None = None) -> SamplerParams:
        """``params`` validated into this sampler's parameter model."""
        if params is None or isinstance(params, dict):
            return self.Params(**(params or {}))
        return params

    def make(self, params: SamplerParams | dict[str, Any] | None = None) -> Sampler:
        """A new sampler (for a :class:`MetaParams` sampler, with its base built too)."""
        p = self.params(params)
        if not isinstance(p, MetaParams):
            return self.factory(p)
        if self.samplers is None:
            raise PluginError(
                f"sampler {self.name!r} builds on a base sampler, so it needs the registry it "
                f"was registered in: take it from registry.sampler({self.name!r}) (or "
                f"spec.bound(registry.sampler))"
            )
        base = self.samplers(p.base)
        return self.factory(p, base.make(base.params(p.base_values())))


class MetaParams(SamplerParams):
    """Parameters of a sampler over a base sampler; the base's own parameters sit beside
    these (``sampler=ensemble sampler.base=delta_uniform sampler.delta=3``)."""

    model_config = ConfigDict(extra="allow", validate_assignment=True)
    base: str = Field("uniform", description="the base sampler")

    def base_values(self) -> dict[str, Any]:
        """The base sampler's parameters (every key this model does not declare)."""
        return dict(self.model_extra or {})


def _draw(
    versions: Sequence[VersionInfo], weights: np.ndarray, rng: np.random.Generator
) -> list[VersionInfo]:
    """One version drawn with probability proportional to ``weights`` (uniform if all 0)."""
    w = np.asarray(weights, dtype=np.float64)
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
        10, description="an int k: the newest k versions; a float in (0, 1]: the newest fraction"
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
        1.0, ge=0.0, le=1.0, description="centre as a quantile of the archive (1.0 = the newest)"
    )
    sigma: float = Field(0.2, ge=0.0, description="std as a fraction of the archive's length")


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


class Gauss(Sampler):
    """Gauss-prob (thesis 3.2.6): a discretised normal over the version index."""

    Params = GaussParams

    def choose(
        self, versions: Sequence[VersionInfo], rng: np.random.Generator
    ) -> list[VersionInfo]:
        p = self.params
        return _draw(versions, gauss_weights(len(versions), p.mean, p.sigma), rng)


class PFSPParams(SamplerParams):
    weighting: Literal["hard", "var", "linear"] = Field(
        "hard", description="hard: (1-x)^p, var: x(1-x), linear: 1-x; x = learner's win rate"
    )
    p: float = Field(2.0, gt=0.0, description="exponent of the hard weighting")
    prior_wins: float = Field(0.5, ge=0.0, description="prior wins added to every version")
    prior_games: float = Field(1.0, gt=0.0, description="prior games added to every version")


def pfsp_weights(x: np.ndarray, weighting: str, p: float) -> np.ndarray:
    """AlphaStar's prioritised fictitious self-play weights for win rates ``x``."""
    x = np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0)
    if weighting == "hard":
        return (1.0 - x) ** p
    if weighting == "var":
        return x * (1.0 - x)
    return 1.0 - x


class PFSP(Sampler):
    """Prioritised fictitious self-play (AlphaStar): versions the learner beats less often
    are drawn more often. Win rates come from the run's episodes, with a prior."""

    Params = PFSPParams

    def choose(
        self, versions: Sequence[VersionInfo], rng: np.random.Generator
    ) -> list[VersionInfo]:
        p = self.params
        stats = self.context.win_stats() if self.context else {}
        x = np.array(
            [
                (stats.get(v.id, (0, 0))[0] + p.prior_wins)
                / (stats.get(v.id, (0, 0))[1] + p.prior_games)
                for v in versions
            ]
        )
        return _draw(versions, pfsp_weights(x, p.weighting, p.p), rng)


class CompetitiveParams(SamplerParams):
    eval_every: int = Field(1, ge=1, description="rounds between online tournaments")
    eval_episodes: int = Field(3, ge=1, description="episodes against each version")
    floor: float = Field(0.05, ge=0.0, description="weight every version keeps")


class Competitive(Sampler):
    """Competitive-based (thesis 3.2.9): an online master tournament every ``eval_every``
    rounds plays the current learner against the archive; versions are then drawn in
    proportion to how hard they are to beat (1 - the learner's win rate, plus a floor)."""

    Params = CompetitiveParams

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

    def choose(
        self, versions: Sequence[VersionInfo], rng: np.random.Generator
    ) -> list[VersionInfo]:
        w = np.array([1.0 - self.scores.get(v.id, 0.5) + self.params.floor for v in versions])
        return _draw(versions, w, rng)

    def state_dict(self) -> dict[str, Any]:
        return {"scores": dict(self.scores), "evaluated_round": self.evaluated_round}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.scores = {k: float(v) for k, v in state.get("scores", {}).items()}
        self.evaluated_round = int(state.get("evaluated_round", -(10**9)))


class EnsembleParams(MetaParams):
    k: int = Field(3, ge=1, description="versions that act together")


class PopulationParams(MetaParams):
    population_size: int = Field(
        5, ge=1, description="learners per team (unless the run's population_size says otherwise)"
    )


class Meta(Sampler):
    """Shared machinery of samplers built on a base sampler."""

    def __init__(self, params: MetaParams, base: Sampler) -> None:
        super().__init__(params)
        self.base = base

    def bind(self, context: SamplerContext) -> None:
        super().bind(context)
        self.base.bind(context)

    def prepare(self, round: int, versions: Sequence[VersionInfo]) -> None:
        self.base.prepare(round, versions)

    def state_dict(self) -> dict[str, Any]:
        return {"base": self.base.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.base.load_state_dict(state.get("base", {}))


class Ensemble(Meta):
    """Ensemble-based (thesis 3.2.8): ``k`` versions drawn by the base sampler act together
    (mean action for Box, mean action probabilities for Discrete)."""

    Params = EnsembleParams

    def choose(
        self, versions: Sequence[VersionInfo], rng: np.random.Generator
    ) -> list[VersionInfo]:
        return [self.base.pick(versions, rng)[0] for _ in range(self.params.k)]


class Population(Meta):
    """Population-archive (thesis 3.2.7): P learners per team share one archive; the base
    sampler draws over every population's versions (an int delta window becomes delta x P)."""

    Params = PopulationParams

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
BUILTIN_BY_NAME = {s.name: s for s in BUILTIN_SAMPLERS}


@hookimpl
def spwrap_register_samplers() -> list[SamplerSpec]:
    return list(BUILTIN_SAMPLERS)
