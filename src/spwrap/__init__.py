"""spwrap: self-play reinforcement learning for competitive PettingZoo environments.

Example:
    >>> from spwrap import SelfPlayWrapper  # doctest: +SKIP
    >>> sp = SelfPlayWrapper(env_fn, teams={"predator": "adversary_*", "prey": "agent_*"})  # doctest: +SKIP
"""

from __future__ import annotations

import importlib
from typing import Any

from spwrap.envpack import BatchedEnv, EnvPack, Opponent, ScriptedFactory
from spwrap.errors import SpwrapError
from spwrap.hookspecs import hookimpl
from spwrap.params import PluginParams
from spwrap.teams import EpisodeResult, TeamSpec

__version__ = "0.1.0"

_LAZY = {
    "SelfPlayVecEnv": "spwrap.selfplay",
    "SelfPlayEnv": "spwrap.gym_view",
    "SelfPlayWrapper": "spwrap.wrapper.selfplay_wrapper",
    "FrozenPolicy": "spwrap.policies.frozen",
    "RandomOpponent": "spwrap.policies.frozen",
    "Archive": "spwrap.storage.archive",
    "build_registry": "spwrap.registry",
    "get_registry": "spwrap.registry",
    # what a plugin's sampler subclasses, registers and picks from
    "Sampler": "spwrap.samplers",
    "SamplerParams": "spwrap.samplers",
    "SamplerSpec": "spwrap.samplers",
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
