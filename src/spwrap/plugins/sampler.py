"""The sampler contract: which archived version plays an opponent team next.

A sampler gets a read-only, oldest-first sequence of one team's versions and a seeded
generator and returns the version(s) to play (one, or ``k`` for an ensemble). Its state
(for example a cyclic position) is saved with the run through ``state_dict``. This module
holds only the contract (:class:`Sampler`, :class:`SamplerParams`, :class:`SamplerSpec`,
:class:`SamplerContext`, and :class:`MetaParams` / :class:`Meta` for a sampler over a base
sampler); the built-in catalog (``latest``, ``uniform``, ..., ``population``) is a plugin
like any other, in :mod:`spwrap.builtin.samplers`.

Register a sampler from a plugin::

    @hookimpl
    def spwrap_register_samplers():
        return [SamplerSpec("newest_two", NewestTwo, doc="uniform over the 2 newest")]
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np
from pydantic import ConfigDict, Field, field_validator

from spwrap.errors import PluginError
from spwrap.params import PluginParams
from spwrap.storage.store import VersionInfo


class SamplerParams(PluginParams):
    """Parameters every sampler takes."""

    latest_ratio: float = Field(
        default=0.0,
        ge=0.0,
        le=1.0,
        description="probability of playing the newest version instead of the sampler's pick "
        "(ML-Agents' play_against_latest_model_ratio)",
    )
    scripted: list[str] = Field(
        default_factory=list, description="names of the env pack's scripted bots to mix in"
    )
    scripted_ratio: float = Field(
        default=0.0, ge=0.0, le=1.0, description="probability of playing one of the scripted bots"
    )

    @field_validator("scripted", mode="before")
    @classmethod
    def _split(cls, v: Any) -> Any:
        return [x.strip() for x in v.split(",") if x.strip()] if isinstance(v, str) else v


class SamplerContext(Protocol):
    """What a sampler may ask of the run (given by the opponent pool)."""

    @property
    def learner_team(self) -> str:
        """The team that learns against the sampler's picks."""
        ...

    @property
    def opponent_team(self) -> str:
        """The team the sampler picks versions of."""
        ...

    @property
    def population(self) -> int:
        """The learner's population index."""
        ...

    def win_stats(self) -> dict[str, tuple[int, int]]:
        """Opponent version id -> (learner wins, games) over the run's committed episodes."""
        ...

    def evaluate(self, version_ids: Sequence[str], episodes: int) -> dict[str, float]:
        """Play the current learner against each version; version id -> learner win rate."""
        ...


class Sampler:
    """Base class: subclass and implement :meth:`choose` (and the state methods if stateful).

    A subclass with its own parameter model sets ``Params`` and annotates ``params`` with
    it (``params: DeltaParams``), so its fields are typed.
    """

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
        """The sampler's own pick (``latest_ratio`` is applied by :meth:`pick`)."""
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
    base: str = Field(default="uniform", description="the base sampler")

    def base_values(self) -> dict[str, Any]:
        """The base sampler's parameters (every key this model does not declare)."""
        return dict(self.model_extra or {})


class Meta(Sampler):
    """Base class of a sampler over a base sampler: its spec's factory is called as
    ``factory(params, base)``; binding, phase starts and state go through to the base."""

    params: MetaParams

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
