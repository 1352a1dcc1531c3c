"""Env packs: the plugin kind that makes environments.

An env pack makes a PettingZoo ``ParallelEnv`` from its parameters, names its teams
(:class:`~spwrap.env.teams.TeamSpec`), decides who won a finished episode, and may ship scripted
opponents. Register an instance through the ``spwrap_register_env_packs`` hook::

    class MyPack(EnvPack):
        name = "my_env"

        class Params(PluginParams):
            size: int = 5

        def make_env(self, params, render_mode=None):
            return MyParallelEnv(size=params.size, render_mode=render_mode)

        def team_spec(self, params):
            return TeamSpec({"red": "red_*", "blue": "blue_*"})
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np
from pettingzoo import ParallelEnv

from spwrap.env.teams import EpisodeResult, TeamSpec, higher_return
from spwrap.params import PluginParams


@runtime_checkable
class Opponent(Protocol):
    """Anything that acts for a batch of agents: a frozen version, a scripted bot, an ensemble.

    ``act`` gets observations stacked on axis 0 (one row per agent) and returns one action
    row per agent. It must not keep per-agent state between calls.
    """

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray: ...


class BatchedEnv(Protocol):
    """B copies of an env stepped with array operations: the optional fast path of a pack.

    Every agent of a copy shares ``observation_space`` and ``action_space``; arrays are laid
    out ``(B, N, ...)`` with agents in the order of ``agents``. A finished copy stays frozen
    (zero rewards) until :meth:`reset_copies` resets it.

    A core whose agents observe different lengths (simple_tag: a predator sees one more
    prey velocity than a prey) may also have ``observation_spaces``, agent -> 1-D Box: its
    rows are still ``observation_space``'s (the longest), an agent's own numbers first and
    zeros after them (as SuperSuit's ``pad_observations_v0``), and spwrap hands each team
    only its own part (:func:`agent_observation_spaces`).
    """

    agents: list[str]
    n_copies: int
    observation_space: gym.Space
    action_space: gym.Space
    #: team name (or ``None`` for a draw) of each winner code ``step`` returns
    winner_names: tuple[str | None, ...]

    def reset(self, seed: int | None = None) -> np.ndarray:
        """Reset every copy (copy ``i`` seeded ``seed + i``); ``(B, N, *obs)``."""
        ...

    def reset_copies(self, mask: np.ndarray, seed: int | None = None) -> np.ndarray:
        """Reset the copies where ``mask`` is true; all observations ``(B, N, *obs)``."""
        ...

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(obs, rewards (B, N), terminated (B, N), truncated (B, N), winner codes (B,))``."""
        ...


def agent_observation_spaces(env: Any) -> list[gym.Space]:
    """Each agent's observation space in a batched env, in the order of ``env.agents``: its
    entry of the optional ``observation_spaces``, else the shared ``observation_space``."""
    own = getattr(env, "observation_spaces", None)
    if own is None:
        return [env.observation_space for _ in env.agents]
    return [own[a] for a in env.agents]


#: ``factory(team, observation_space, action_space, seed) -> Opponent``
ScriptedFactory = Callable[[str, gym.Space, gym.Space, int], Opponent]


class EnvPack:
    """Base class of env packs; subclass it, set ``name`` and implement the two methods."""

    name: ClassVar[str] = ""
    Params: ClassVar[type[PluginParams]] = PluginParams
    doc: ClassVar[str] = ""

    def make_env(self, params: Any, render_mode: str | None = None) -> ParallelEnv:
        """Return a new ParallelEnv for ``params`` (an instance of ``self.Params``)."""
        raise NotImplementedError

    def team_spec(self, params: Any) -> TeamSpec:
        """Return the teams of the env made with ``params``."""
        raise NotImplementedError

    def outcome(self, result: EpisodeResult) -> str | None:
        """Winner team of a finished episode, or ``None`` for a draw.

        Default: the ``winner`` key an env puts in its final infos, else the higher return.
        """
        return higher_return(result)

    def scripted_opponents(self, params: Any) -> dict[str, ScriptedFactory]:
        """Named scripted bots this pack ships (``{"pursuit": factory, ...}``)."""
        return {}

    def scripted_roles(self, params: Any) -> dict[str, str]:
        """The team each scripted bot is a reference for (``{"pursuit": "predator"}``).

        The gauntlet plays a team's versions only against bots made for another team (an
        evasion bot playing the predators says nothing). A bot not named here is a
        reference for every team; the default names none.
        """
        return {}

    def make_batched_env(self, params: Any, n: int) -> BatchedEnv | None:
        """``n`` copies as one :class:`BatchedEnv`, if this pack has a batched core.

        spwrap then trains on it instead of ``n`` env objects; ``None`` (the default) means
        the pack has none.
        """
        return None

    def params(self, values: dict[str, Any] | None = None) -> PluginParams:
        """Validate ``values`` into this pack's parameter model."""
        return self.Params(**(values or {}))
