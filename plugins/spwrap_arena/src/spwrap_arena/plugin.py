"""The ``arena`` env pack and its registration through the ``spwrap`` hooks.

Select it with ``env=arena``; its parameters are :class:`~spwrap_arena.params.ArenaParams`
(``env.n_predators=2``, ``env.randomize=true``, ...). Besides the ParallelEnv the pack makes a
numpy-batched core (:meth:`ArenaPack.make_batched_env`) and ships two scripted opponents,
``pursuit`` and ``evasion``.

Example:
    >>> pack = ArenaPack()
    >>> env = pack.make_env(pack.params({"randomize": True}))
    >>> pack.team_spec(pack.params()).resolve(env.possible_agents)
    {'predator': ['predator_0'], 'prey': ['prey_0']}
"""

from __future__ import annotations

from typing import ClassVar

from spwrap.envpack import EnvPack, ScriptedFactory
from spwrap.hookspecs import hookimpl
from spwrap.teams import TeamSpec
from spwrap_arena.batched import BatchedArena
from spwrap_arena.bots import evasion, pursuit
from spwrap_arena.env import ArenaEnv
from spwrap_arena.params import ArenaParams


class ArenaPack(EnvPack):
    """Evorobot-style 2D predator-prey arena with differential-drive MarXbot robots."""

    name: ClassVar[str] = "arena"
    Params: ClassVar[type[ArenaParams]] = ArenaParams
    doc: ClassVar[str] = (
        "evorobotpy2 ErPredprey-style arena: 3 x 3 m walls, differential-drive robots, "
        "24 sensors (infrared, camera, ground, time, bias), catch under 170 mm, 1000 steps"
    )

    def make_env(self, params: ArenaParams, render_mode: str | None = None) -> ArenaEnv:
        """A new :class:`~spwrap_arena.env.ArenaEnv` for ``params``."""
        return ArenaEnv(render_mode=render_mode, **params.model_dump())

    def make_batched_env(self, params: ArenaParams, n: int) -> BatchedArena:
        """A :class:`~spwrap_arena.batched.BatchedArena` of ``n`` copies for ``params``."""
        return BatchedArena(n, **params.model_dump())

    def team_spec(self, params: ArenaParams) -> TeamSpec:
        """Predators ``predator_*`` against prey ``prey_*``."""
        return TeamSpec({"predator": "predator_*", "prey": "prey_*"})

    def scripted_opponents(self, params: ArenaParams) -> dict[str, ScriptedFactory]:
        """``pursuit`` (chases, for the predators) and ``evasion`` (flees, for the prey)."""
        return {"pursuit": pursuit, "evasion": evasion}


@hookimpl
def spwrap_register_env_packs() -> list[EnvPack]:
    """Register the ``arena`` env pack."""
    return [ArenaPack()]
