"""What the predator-prey env packs share: their teams, winner codes and reference bots.

The thesis' packs (``arena``, ``drones``, ``mpe_tag``) all pit a team ``predator`` against a
team ``prey``, and each ships the same two scripted references: ``pursuit`` (the predators'
reference, it chases) and ``evasion`` (the prey's, it flees), whose knobs are the pack
parameters ``bot_*``. A pack of that kind subclasses :class:`PredatorPreyPack` and writes only
how its agents are named and the factory of each bot (:meth:`PredatorPreyPack.bot`,
often one :class:`BotFactory`); the bots use :func:`check_bot`, :func:`bot_knobs` and
:func:`unit_rows`, and a batched core the winner codes :data:`PREDATOR_WON` and
:data:`PREY_WON`.

Example:
    >>> class ToyBot:
    ...     def __init__(self, mode, team, noise=0.1, seed=0):
    ...         check_bot("toy", mode, team)
    ...         self.mode, self.noise = mode, noise
    ...     def act(self, obs, deterministic=False):
    ...         return np.zeros((len(obs), 2), dtype=np.float32)
    >>> class ToyPack(PredatorPreyPack):
    ...     name = "toy_tag"
    ...     class Params(PluginParams):
    ...         bot_noise: float = 0.2
    ...     def bot(self, params, mode):
    ...         return BotFactory(ToyBot, mode, **bot_knobs(params))
    >>> pack = ToyPack()
    >>> evasion = pack.scripted_opponents(pack.params())["evasion"]
    >>> evasion("prey", None, None, 0).noise, pack.scripted_roles(pack.params())
    (0.2, {'pursuit': 'predator', 'evasion': 'prey'})
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from spwrap.env.teams import TeamSpec
from spwrap.errors import ConfigError
from spwrap.params import PluginParams
from spwrap.plugins.envpack import EnvPack, Opponent, ScriptedFactory

#: ``winner`` codes of a predator-prey batched core (after
#: :data:`spwrap.env.batched.core.RUNNING`, 0), and the team name of each code.
PREDATOR_WON, PREY_WON = 1, 2
PREDATOR_PREY_WINNERS: tuple[str | None, ...] = (None, "predator", "prey")

#: The reference bots of a predator-prey pack, and the team each one is the reference for.
BOT_MODES = ("pursuit", "evasion")
BOT_TEAMS = ("predator", "prey")

#: The prefix of the pack parameters that are its bots' knobs (``env.bot_noise=0.2``).
BOT_PREFIX = "bot_"


def check_bot(kind: str, mode: str, team: str) -> None:
    """Reject a bot ``mode`` other than ``pursuit``/``evasion`` or a ``team`` other than
    ``predator``/``prey``.

    Args:
        kind: what the error calls the bot (``"drone"``: "unknown drone bot ...").

    Raises:
        ConfigError: naming the bad value and the ones accepted.
    """
    if mode not in BOT_MODES:
        raise ConfigError(f"unknown {kind} bot {mode!r}; available: {', '.join(BOT_MODES)}")
    if team not in BOT_TEAMS:
        accepted = " or ".join(repr(t) for t in BOT_TEAMS)
        raise ConfigError(f"{kind} bots play team {accepted}, got {team!r}")


def bot_knobs(params: PluginParams) -> dict[str, Any]:
    """The pack parameters named ``bot_*``, without the prefix: ``bot_noise`` -> ``noise``.

    A pack's bots take their knobs under those names, so a new ``bot_*`` parameter reaches
    the bots with no other change.
    """
    return {
        name[len(BOT_PREFIX) :]: value
        for name, value in params.model_dump().items()
        if name.startswith(BOT_PREFIX)
    }


class BotFactory:
    """The :data:`~spwrap.plugins.envpack.ScriptedFactory` of a bot that reads rows of a known
    layout: ``factory(team, observation_space, action_space, seed)`` returns
    ``make(mode, team, seed=seed, **kwargs)`` (the spaces are not passed on).

    Like a :func:`functools.partial` it names its function as ``func``: the gauntlet hashes a
    reference with the version of the package ``make`` is defined in (the pack's, not
    spwrap's). It pickles when ``make`` does, so it reaches subprocess workers.
    """

    def __init__(self, make: Callable[..., Opponent], mode: str, **kwargs: Any) -> None:
        self.func = make
        self.mode = mode
        self.kwargs = kwargs

    def __call__(
        self, team: str, observation_space: gym.Space, action_space: gym.Space, seed: int
    ) -> Opponent:
        return self.func(self.mode, team, seed=seed, **self.kwargs)


def unit_rows(v: np.ndarray) -> np.ndarray:
    """Rows of ``v`` scaled to length 1 (zero rows stay zero): a bot's wanted directions."""
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(norm > 1e-9, v / np.maximum(norm, 1e-9), 0.0)


class PredatorPreyPack(EnvPack):
    """An env pack of team ``predator`` against team ``prey``, with ``pursuit``/``evasion`` bots.

    Set ``name``, ``Params``, the agent-name patterns ``predators``/``prey`` and implement
    ``make_env`` and :meth:`bot`.
    """

    #: The agent-name pattern of each team (:class:`~spwrap.env.teams.TeamSpec`).
    predators: ClassVar[str] = "predator_*"
    prey: ClassVar[str] = "prey_*"

    def team_spec(self, params: Any) -> TeamSpec:
        """Team ``predator`` (the agents matching ``predators``) against ``prey``."""
        return TeamSpec({"predator": self.predators, "prey": self.prey})

    def bot(self, params: Any, mode: str) -> ScriptedFactory:
        """The factory of bot ``mode`` (``pursuit`` or ``evasion``) with the knobs of
        ``params``; either bot plays either team."""
        raise NotImplementedError

    def scripted_opponents(self, params: Any) -> dict[str, ScriptedFactory]:
        """``pursuit`` and ``evasion``, each made by :meth:`bot`."""
        return {mode: self.bot(params, mode) for mode in BOT_MODES}

    def scripted_roles(self, params: Any) -> dict[str, str]:
        """The team each scripted bot is the reference for: ``pursuit`` plays the predators,
        ``evasion`` the prey (so a gauntlet plays a prey version against ``pursuit`` and a
        predator version against ``evasion``, not against a bot playing the wrong role)."""
        return dict(zip(BOT_MODES, BOT_TEAMS, strict=True))
