"""spwrap env pack ``pettingzoo``: any importable PettingZoo ParallelEnv, teams by pattern.

Example:
    spwrap run env=pettingzoo env.module=mpe2.simple_tag_v4 env.kwargs.num_obstacles=0 \\
        teams.predator='adversary_*' teams.prey='agent_*'
"""

from __future__ import annotations

from typing import Any

from spwrap_pettingzoo.plugin import PettingZooParams, make_parallel_env

__all__ = ["PettingZooParams", "make_parallel_env", "parallel_env"]


def parallel_env(module: str, render_mode: str | None = None, **kwargs: Any) -> Any:
    """``parallel_env(module="mpe2.simple_tag_v4", num_obstacles=0)``: the module's env."""
    return make_parallel_env(PettingZooParams(module=module, kwargs=kwargs), render_mode)
