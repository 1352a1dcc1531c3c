"""The VecEnv of one team of a :class:`~spwrap.wrapper.selfplay_wrapper.SelfPlayWrapper`."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from spwrap.env.vec.selfplay import SelfPlayVecEnv


@dataclass(frozen=True)
class TurnHooks:
    """What a :class:`WrapperVecEnv` tells the run it trains in.

    Args:
        before_reset: the VecEnv is about to reset (every opponent needs a version).
        before_step: the VecEnv is about to step (the team's turn may begin).
        episode_done: a copy finished an episode: its outcome and the transitions so far.
    """

    before_reset: Callable[[], None]
    before_step: Callable[[], None]
    episode_done: Callable[[dict[str, Any], int], None]


class WrapperVecEnv(SelfPlayVecEnv):
    """The :class:`SelfPlayVecEnv` of one team of a :class:`~spwrap.wrapper.selfplay_wrapper.SelfPlayWrapper`: it also tells
    the wrapper of its resets, its steps and every finished episode (:class:`TurnHooks`),
    which the wrapper stores in the run's episode log."""

    def __init__(self, hooks: TurnHooks, *args: Any, **kwargs: Any) -> None:
        """``hooks``, then :class:`SelfPlayVecEnv`'s arguments."""
        super().__init__(*args, **kwargs)
        self.hooks = hooks
        self.transitions = 0

    def reset(self) -> np.ndarray:
        self.hooks.before_reset()
        return super().reset()

    def step_wait(self) -> Any:
        self.hooks.before_step()
        obs, rewards, dones, infos = super().step_wait()
        self.transitions += self.num_envs
        for i in np.flatnonzero(dones):
            if i % self.k == 0:  # one outcome per finished copy
                self.hooks.episode_done(infos[i]["outcome"], self.transitions)
        return obs, rewards, dones, infos
