"""spwrap-arena: an evorobot-style 2D differential-drive predator-prey arena for spwrap.

Like a PettingZoo env module, it exposes :func:`parallel_env`::

    import spwrap_arena
    env = spwrap_arena.parallel_env(n_predators=2, randomize=True)

The parts: :mod:`~spwrap_arena.physics` (kinematics, walls, contacts),
:mod:`~spwrap_arena.sensors` (the 24 observations, layout in its docstring),
:mod:`~spwrap_arena.batched` (the numpy core stepping ``B`` copies),
:mod:`~spwrap_arena.env` (the ParallelEnv, a one-copy core), :mod:`~spwrap_arena.bots`
(scripted opponents), :mod:`~spwrap_arena.render` and :mod:`~spwrap_arena.plugin`.
"""

from __future__ import annotations

from typing import Any

from spwrap_arena.batched import ArenaError, BatchedArena, StepResult
from spwrap_arena.env import ArenaEnv
from spwrap_arena.params import ArenaParams

__all__ = [
    "ArenaEnv",
    "ArenaError",
    "ArenaParams",
    "BatchedArena",
    "StepResult",
    "parallel_env",
]


def parallel_env(render_mode: str | None = None, **kwargs: Any) -> ArenaEnv:
    """Make the arena ParallelEnv; ``kwargs`` are the fields of :class:`ArenaParams`
    (and ``render_size``)."""
    return ArenaEnv(render_mode=render_mode, **kwargs)
