"""The ``pettingzoo`` env pack: wrap an env no one here wrote.

``env.module`` names a module (``mpe2.simple_tag_v4``), whose ``parallel_env`` function is
called, or ``module:attr`` (``my_pkg.envs:PursuitEnv``) where ``attr`` is a ParallelEnv
subclass, a function named ``parallel_env`` or ``env``, or a function of any name defined at
the top level of a module of your own (``myenvs:make_env``; not of the standard library or an
installed package: :mod:`spwrap.env.envref` has the rule); nothing else is ever called. The
factory gets ``env.kwargs`` and must return a PettingZoo ParallelEnv. Teams come from the config: ``teams.<team>=PATTERNS``.
The winner is the ``winner`` key of the env's final infos if it sets one, else the team with
the higher mean return.

This is also how a run records an env made in Python: ``SelfPlayWrapper(env_fn, ...)`` and
``spwrap.api.run(..., env_fn=...)`` write ``env_fn`` as ``env.module=MODULE:NAME`` and
``env.kwargs`` (:mod:`spwrap.env.envref`) when it has such a name, else ``env.unnamed``.
"""

from __future__ import annotations

from typing import Any

from pettingzoo import ParallelEnv
from pydantic import Field

from spwrap.env import envref
from spwrap.env.envref import FACTORY_NAMES as ENVREF_FACTORY_NAMES
from spwrap.env.teams import TeamSpec
from spwrap.errors import ConfigError
from spwrap.params import PluginParams
from spwrap.plugins.envpack import EnvPack
from spwrap.plugins.hookspecs import hookimpl


class PettingZooParams(PluginParams):
    """Parameters of the ``pettingzoo`` pack."""

    module: str = Field(
        "",
        description="module (its parallel_env function) or module:attr, attr a ParallelEnv "
        "subclass, a function named parallel_env or env, or a function of a module of your own",
    )
    kwargs: dict[str, Any] = Field(default_factory=dict, description="arguments of the factory")
    unnamed: str = Field(
        "",
        description="set when the run was made with an env_fn that has no importable name "
        "(a lambda, a function of a script run by path): why; the evaluation commands then "
        "need env_fn= (spwrap.api) or env.module=",
    )


#: Function names accepted as env factories anywhere (PettingZoo's conventions); one list
#: with the one :mod:`spwrap.env.envref` records an ``env_fn`` by.
FACTORY_NAMES = ENVREF_FACTORY_NAMES

#: ``module`` or ``module:attr`` -> the factory, refused unless :mod:`spwrap.env.envref`'s
#: rule allows it (``os:system``, ``builtins:eval``, ``subprocess:run`` never are).
resolve_factory = envref.resolve_factory


def make_parallel_env(params: PettingZooParams, render_mode: str | None = None) -> ParallelEnv:
    """Import ``params.module`` and call its env factory with ``params.kwargs``."""
    if not params.module and params.unnamed:
        raise ConfigError(envref.unnamed_message(params.unnamed))
    if not params.module:
        raise ConfigError(
            "env=pettingzoo needs env.module=MODULE (for example env.module=mpe2.simple_tag_v4)"
        )
    factory = resolve_factory(params.module)
    kwargs = dict(params.kwargs)
    if render_mode is not None:
        kwargs["render_mode"] = render_mode
    try:
        env = factory(**kwargs)
    except TypeError as exc:
        raise ConfigError(
            f"env.kwargs {params.kwargs} rejected by {params.module}: {exc}"
        ) from None
    return envref.checked_env(env, params.module)


class PettingZooPack(EnvPack):
    """Any importable PettingZoo ParallelEnv; teams from ``teams.<team>=PATTERNS``."""

    name = "pettingzoo"
    Params = PettingZooParams
    doc = "any importable ParallelEnv (env.module=...), teams given by agent-name patterns"

    def make_env(self, params: PettingZooParams, render_mode: str | None = None) -> ParallelEnv:
        return make_parallel_env(params, render_mode)

    def team_spec(self, params: PettingZooParams) -> TeamSpec:
        raise ConfigError(
            "env=pettingzoo needs its teams: teams.<team>=PATTERNS for each team, "
            "for example teams.predator='adversary_*' teams.prey='agent_*'"
        )


@hookimpl
def spwrap_register_env_packs() -> list[EnvPack]:
    return [PettingZooPack()]
