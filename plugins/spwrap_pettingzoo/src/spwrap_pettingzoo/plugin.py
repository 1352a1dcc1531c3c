"""The ``pettingzoo`` env pack: wrap an env no one here wrote.

``env.module`` names a module (``mpe2.simple_tag_v4``), whose ``parallel_env`` function is
called, or ``module:attr`` (``my_pkg.envs:PursuitEnv``) where ``attr`` is a ParallelEnv
subclass or a function named ``parallel_env`` or ``env``; nothing else is ever called. The
factory gets ``env.kwargs`` and must return a PettingZoo ParallelEnv. Teams come from the config: ``teams.<team>=PATTERNS``.
The winner is the ``winner`` key of the env's final infos if it sets one, else the team with
the higher mean return.

This is also how a run records an env made in Python: ``SelfPlayWrapper(env_fn, ...)`` and
``spwrap.api.run(..., env_fn=...)`` write ``env_fn`` as ``env.module=MODULE:NAME`` and
``env.kwargs`` (:mod:`spwrap.env.envref`), and accept only the factories this contract calls.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Callable
from typing import Any

from pettingzoo import ParallelEnv
from pydantic import Field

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
        description="module (its parallel_env function) or module:attr, "
        "attr a ParallelEnv subclass or a function named parallel_env or env",
    )
    kwargs: dict[str, Any] = Field(default_factory=dict, description="arguments of the factory")


#: Function names accepted as env factories (PettingZoo's conventions); one list with the
#: one :mod:`spwrap.env.envref` records an ``env_fn`` by.
FACTORY_NAMES = ENVREF_FACTORY_NAMES


def resolve_factory(spec: str) -> Callable[..., Any]:
    """The env factory ``spec`` names, checked against the contract before anything is called.

    ``spec`` is ``module`` (its ``parallel_env`` function) or ``module:attr`` where ``attr`` is
    a :class:`pettingzoo.ParallelEnv` subclass or a function named ``parallel_env`` or
    ``env``. Anything else (``os:system``, ``builtins:eval``) is refused: a run's config is
    data, and the only code it may lead to is an env module's constructor.
    """
    modname, sep, attr = spec.partition(":")
    if not modname or (sep and not attr) or not all(p.isidentifier() for p in modname.split(".")):
        raise ConfigError(
            f"env.module={spec!r} is not a module path: give MODULE or "
            f"MODULE:ATTR (for example mpe2.simple_tag_v4)"
        )
    if sep and not attr.isidentifier():
        raise ConfigError(
            f"env.module={spec!r}: {attr!r} is not a name in {modname}; give a "
            f"ParallelEnv subclass or a function named parallel_env or env"
        )
    try:
        module = importlib.import_module(modname)
    except ImportError as exc:
        raise ConfigError(f"env.module={spec!r} cannot be imported: {exc}") from None
    name = attr or "parallel_env"
    factory = getattr(module, name, None)
    if factory is None:
        raise ConfigError(
            f"env.module={spec!r}: {modname} has no {name!r}; give "
            f"{modname}:ATTR with a ParallelEnv subclass or a function named "
            f"parallel_env or env"
        )
    if isinstance(factory, type):
        if issubclass(factory, ParallelEnv):
            return factory
    elif inspect.isfunction(factory) and name in FACTORY_NAMES:
        return factory  # a Python function (never a builtin such as os.system)
    raise ConfigError(
        f"env.module={spec!r}: {modname}.{name} is not an env factory; spwrap "
        f"calls only a pettingzoo.ParallelEnv subclass or a function named "
        f"parallel_env or env"
    )


def make_parallel_env(params: PettingZooParams, render_mode: str | None = None) -> ParallelEnv:
    """Import ``params.module`` and call its env factory with ``params.kwargs``."""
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
    if not isinstance(env, ParallelEnv) and not hasattr(env, "possible_agents"):
        raise ConfigError(
            f"{params.module} returned {type(env).__name__}, not a PettingZoo ParallelEnv"
        )
    return env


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
