"""The ``arena`` env pack and its registration through the ``spwrap`` hooks.

Select it with ``env=arena``; its parameters are
:class:`~spwrap_arena.params.ArenaPackParams` (``env.n_predators=2``, ``env.randomize=true``,
``env.bot_reaction=400``, ...). Besides the ParallelEnv the pack makes a numpy-batched core
(:meth:`ArenaPack.make_batched_env`) and ships two scripted opponents, ``pursuit`` (the
predators' reference) and ``evasion`` (the prey's), see :mod:`spwrap_arena.bots`.

Example:
    >>> pack = ArenaPack()
    >>> env = pack.make_env(pack.params({"randomize": True}))
    >>> pack.team_spec(pack.params()).resolve(env.possible_agents)
    {'predator': ['predator_0'], 'prey': ['prey_0']}
"""

from __future__ import annotations

from functools import partial
from typing import ClassVar, cast

from spwrap.plugins.envpack import BatchedEnv, EnvPack, ScriptedFactory
from spwrap.plugins.hookspecs import hookimpl
from spwrap.plugins.predator_prey import PredatorPreyPack, bot_knobs
from spwrap_arena.batched import BatchedArena
from spwrap_arena.bots import evasion, pursuit
from spwrap_arena.env import ArenaEnv
from spwrap_arena.params import ArenaPackParams


class ArenaPack(PredatorPreyPack):
    """Evorobot-style 2D predator-prey arena with differential-drive MarXbot robots: teams
    ``predator`` (``predator_*``) and ``prey`` (``prey_*``), bots ``pursuit`` and ``evasion``."""

    name: ClassVar[str] = "arena"
    Params: ClassVar[type[ArenaPackParams]] = ArenaPackParams
    doc: ClassVar[str] = (
        "evorobotpy2 ErPredprey-style arena: 3 x 3 m walls, differential-drive robots, "
        "24 sensors (infrared, camera, ground, time, bias), catch under 170 mm, 1000 steps"
    )

    def make_env(self, params: ArenaPackParams, render_mode: str | None = None) -> ArenaEnv:
        """A new :class:`~spwrap_arena.env.ArenaEnv` for ``params``."""
        return ArenaEnv(render_mode=render_mode, **params.env_kwargs())

    def make_batched_env(self, params: ArenaPackParams, n: int) -> BatchedEnv:
        """A :class:`~spwrap_arena.batched.BatchedArena` of ``n`` copies for ``params``."""
        # The protocol declares plain mutable attributes, so mypy wants the exact
        # ``gym.Space`` type where the core has its ``Box``: a cast, not a conversion.
        return cast(BatchedEnv, BatchedArena(n, **params.env_kwargs()))

    def bot(self, params: ArenaPackParams, mode: str) -> ScriptedFactory:
        """``pursuit`` (chases, for the predators) or ``evasion`` (flees, for the prey), with
        the ``bot_*`` knobs of ``params``; either plays either team."""
        if mode == "pursuit":
            return partial(pursuit, turn_gain=params.bot_turn_gain, noise=params.bot_noise)
        return partial(evasion, **bot_knobs(params))


@hookimpl
def spwrap_register_env_packs() -> list[EnvPack]:
    """Register the ``arena`` env pack."""
    return [ArenaPack()]
