"""Hook specifications of spwrap: the only way anything with a user-typed name gets in.

Built-in samplers, backends and env packs register through these very hooks, exactly as a
third-party package does through the ``spwrap`` entry point group::

    # pyproject.toml of a plugin
    [project.entry-points.spwrap]
    my_pack = "my_pack.plugin"

    # my_pack/plugin.py
    from spwrap import hookimpl

    @hookimpl
    def spwrap_register_env_packs():
        return [MyPack()]

Each catalog hook returns a list; spwrap merges the lists of all plugins.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import pluggy

if TYPE_CHECKING:
    from spwrap.plugins.backend import BackendSpec
    from spwrap.plugins.envpack import EnvPack
    from spwrap.plugins.sampler import SamplerSpec

PROJECT_NAME = "spwrap"

hookspec = pluggy.HookspecMarker(PROJECT_NAME)
hookimpl = pluggy.HookimplMarker(PROJECT_NAME)


@hookspec
def spwrap_register_samplers() -> list[SamplerSpec]:
    """Register opponent samplers.

    Returns:
        A list of :class:`spwrap.plugins.sampler.SamplerSpec`, each naming a sampler a user can
        select with ``sampler=<name>``, its parameter model and its factory.
    """
    raise NotImplementedError  # a spec: pluggy calls the implementations


@hookspec
def spwrap_register_backends() -> list[BackendSpec]:
    """Register RL backends (the adapters to an RL library).

    Returns:
        A list of :class:`spwrap.plugins.backend.BackendSpec`, each selectable with
        ``algo=<name>`` or ``teams.<team>.algo=<name>``.
    """
    raise NotImplementedError  # a spec: pluggy calls the implementations


@hookspec
def spwrap_register_env_packs() -> list[EnvPack]:
    """Register environment packs.

    Returns:
        A list of :class:`spwrap.plugins.envpack.EnvPack` instances, each selectable with
        ``env=<name>``: it makes the ParallelEnv, names its teams and decides who won.
    """
    raise NotImplementedError  # a spec: pluggy calls the implementations
