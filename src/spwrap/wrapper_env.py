"""The VecEnv of one team of a :class:`~spwrap.wrapper.SelfPlayWrapper`, and the win
statistics (``pfsp``) its opponent pool counts from the run's episode log."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from spwrap.pool import ENSEMBLE_SEP
from spwrap.selfplay import SelfPlayVecEnv
from spwrap.storage.store import RunStore

WinStats = dict[str, dict[str, tuple[int, int]]]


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
    """The :class:`SelfPlayVecEnv` of one team of a :class:`~spwrap.wrapper.SelfPlayWrapper`: it also tells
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


def count_outcome(stats: WinStats, opponents: Any, won: bool) -> None:
    """One episode more in a learner's wins and games against each opponent version."""
    for team, label in opponents.items():
        for vid in str(label).split(ENSEMBLE_SEP):
            wins, games = stats.setdefault(team, {}).get(vid, (0, 0))
            stats[team][vid] = (wins + int(won), games + 1)


def win_stats(store: RunStore, team: str) -> WinStats:
    """A learner team's wins and games against each opponent version, from the episode log."""
    stats: WinStats = {}
    for row in store.episodes(team):
        count_outcome(stats, json.loads(row["opponents"]), row["winner"] == team)
    return stats
