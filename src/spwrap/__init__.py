"""spwrap: self-play reinforcement learning for competitive PettingZoo environments.

Example:
    >>> from spwrap import SelfPlayWrapper  # doctest: +SKIP
    >>> sp = SelfPlayWrapper(env_fn, teams={"predator": "adversary_*", "prey": "agent_*"})  # doctest: +SKIP
"""

from __future__ import annotations

import importlib
from typing import Any

from spwrap.env.teams import EpisodeResult, TeamSpec
from spwrap.errors import SpwrapError
from spwrap.params import PluginParams
from spwrap.plugins.envpack import BatchedEnv, EnvPack, Opponent, ScriptedFactory
from spwrap.plugins.hookspecs import hookimpl

__version__ = "0.1.0"

_LAZY = {
    "SelfPlayVecEnv": "spwrap.env.vec.selfplay",
    "SelfPlayEnv": "spwrap.env.vec.gym_view",
    "SelfPlayWrapper": "spwrap.wrapper.selfplay_wrapper",
    "FrozenPolicy": "spwrap.policies.frozen",
    "RandomOpponent": "spwrap.policies.frozen",
    "Archive": "spwrap.storage.archive",
    "build_registry": "spwrap.plugins.registry",
    "get_registry": "spwrap.plugins.registry",
    # what a plugin's sampler subclasses, registers and picks from
    "Sampler": "spwrap.plugins.sampler",
    "SamplerParams": "spwrap.plugins.sampler",
    "SamplerSpec": "spwrap.plugins.sampler",
    "VersionInfo": "spwrap.storage.store",
}

__all__ = [
    "BatchedEnv",
    "EnvPack",
    "EpisodeResult",
    "Opponent",
    "PluginParams",
    "ScriptedFactory",
    "SpwrapError",
    "TeamSpec",
    "hookimpl",
    *_LAZY,
]


def __getattr__(name: str) -> Any:
    # Heavy modules (torch, SB3) load on first use, not on ``import spwrap``.
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'spwrap' has no attribute {name!r}")
