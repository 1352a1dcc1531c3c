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

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from pydantic import Field

from spwrap.envpack import PackParams
from spwrap.hookspecs import hookimpl
from spwrap.store import VersionInfo


class SamplerParams(PackParams):
    """Parameters every sampler takes."""

    latest_ratio: float = Field(
        0.0, ge=0.0, le=1.0,
        description="probability of playing the newest version instead of the sampler's pick "
                    "(ML-Agents' play_against_latest_model_ratio)")


class Sampler:
    """Base class: subclass and implement :meth:`choose` (and the state methods if stateful)."""

    Params: type[SamplerParams] = SamplerParams

    def __init__(self, params: SamplerParams | None = None) -> None:
        self.params = params if params is not None else self.Params()

    def pick(self, versions: Sequence[VersionInfo], rng: np.random.Generator) -> list[VersionInfo]:
        """The version(s) to play, from ``versions`` (oldest first, never empty)."""
        if not versions:
            raise ValueError("a sampler needs at least one version to pick from")
        ratio = self.params.latest_ratio
        if ratio > 0.0 and rng.random() < ratio:
            return [versions[-1]]
        return self.choose(versions, rng)

    def choose(self, versions: Sequence[VersionInfo], rng: np.random.Generator) -> list[VersionInfo]:
        raise NotImplementedError

    def state_dict(self) -> dict[str, Any]:
        """JSON-able state to save with the run."""
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned."""


@dataclass(frozen=True)
class SamplerSpec:
    """A registered sampler: ``sampler=<name>`` selects it, ``sampler.<param>=...`` sets it."""

    name: str
    factory: Callable[[SamplerParams], Sampler]
    Params: type[SamplerParams] = SamplerParams
    doc: str = ""

    def make(self, params: SamplerParams | dict[str, Any] | None = None) -> Sampler:
        if params is None or isinstance(params, dict):
            params = self.Params(**(params or {}))
        return self.factory(params)


class Latest(Sampler):
    """The naive algorithm (thesis 3.2.2): always the newest version."""

    def choose(self, versions: Sequence[VersionInfo], rng: np.random.Generator) -> list[VersionInfo]:
        return [versions[-1]]


class Uniform(Sampler):
    """The standard algorithm (Bansal et al. 2017, thesis 3.2.3): uniform over all versions."""

    def choose(self, versions: Sequence[VersionInfo], rng: np.random.Generator) -> list[VersionInfo]:
        return [versions[int(rng.integers(len(versions)))]]


BUILTIN_SAMPLERS = [
    SamplerSpec("latest", Latest, doc=Latest.__doc__ or ""),
    SamplerSpec("uniform", Uniform, doc=Uniform.__doc__ or ""),
]


@hookimpl
def spwrap_register_samplers() -> list[SamplerSpec]:
    return list(BUILTIN_SAMPLERS)
