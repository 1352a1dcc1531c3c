"""The ``pettingzoo`` env pack: wrap an env no one here wrote.

``env.module`` names a module (``mpe2.simple_tag_v3``) or ``module:callable``
(``my_pkg.envs:make_env``); the callable (default ``parallel_env``) gets ``env.kwargs`` and
must return a PettingZoo ParallelEnv. Teams come from the config: ``teams.<team>=PATTERNS``.
The winner is the ``winner`` key of the env's final infos if it sets one, else the team with
the higher mean return.
"""

from __future__ import annotations

import importlib
from typing import Any

from pettingzoo import ParallelEnv
from pydantic import Field

from spwrap.envpack import EnvPack, PackParams
from spwrap.errors import ConfigError
from spwrap.hookspecs import hookimpl
from spwrap.teams import TeamSpec


class PettingZooParams(PackParams):
    """Parameters of the ``pettingzoo`` pack."""

    module: str = Field("", description="module (or module:callable) making the ParallelEnv")
    kwargs: dict[str, Any] = Field(default_factory=dict, description="arguments of the callable")


def make_parallel_env(params: PettingZooParams, render_mode: str | None = None) -> ParallelEnv:
    """Import ``params.module`` and call its env constructor with ``params.kwargs``."""
    if not params.module:
        raise ConfigError("env=pettingzoo needs env.module=MODULE (for example "
                          "env.module=mpe2.simple_tag_v3)")
    modname, _, attr = params.module.partition(":")
    try:
        module = importlib.import_module(modname)
    except ImportError as exc:
        raise ConfigError(f"env.module={params.module!r} cannot be imported: {exc}") from None
    attr = attr or "parallel_env"
    factory = getattr(module, attr, None)
    if not callable(factory):
        raise ConfigError(f"env.module={params.module!r}: {modname} has no callable {attr!r}; "
                          f"give module:callable")
    kwargs = dict(params.kwargs)
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    try:
        env = factory(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"env.kwargs {params.kwargs} rejected by {params.module}: {exc}") from None
    if not isinstance(env, ParallelEnv) and not hasattr(env, "possible_agents"):
        raise ConfigError(f"{params.module}.{attr}() returned {type(env).__name__}, "
                          f"not a PettingZoo ParallelEnv")
    return env


class PettingZooPack(EnvPack):
    """Any importable PettingZoo ParallelEnv; teams from ``teams.<team>=PATTERNS``."""

    name = "pettingzoo"
    Params = PettingZooParams
    doc = "any importable ParallelEnv (env.module=...), teams given by agent-name patterns"

    def make_env(self, params: PettingZooParams, render_mode: str | None = None) -> ParallelEnv:
        return make_parallel_env(params, render_mode)

    def team_spec(self, params: PettingZooParams) -> TeamSpec:
        raise ConfigError("env=pettingzoo needs its teams: teams.<team>=PATTERNS for each team, "
                          "for example teams.predator='adversary_*' teams.prey='agent_*'")


@hookimpl
def spwrap_register_env_packs() -> list[EnvPack]:
    return [PettingZooPack()]
