"""What the two self-play VecEnvs (:mod:`.selfplay`, :mod:`.batched`) share of SB3's
``VecEnv`` API: the step pair (``step_async`` keeps the actions, ``step_wait`` plays them
once), ``env_method`` and ``get_attr`` over the env objects behind the slots, and no gym
wrappers on them; the learner team and how its opponents play.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from spwrap.env.copies import OpponentSource
from spwrap.errors import ConfigError, TeamSpecError

Switch = Literal["episode", "rollout"]


def check_switch(switch: str) -> None:
    """Refuse a ``switch`` that is neither ``"episode"`` nor ``"rollout"``."""
    if switch not in ("episode", "rollout"):
        raise ConfigError(f"switch must be 'episode' or 'rollout', got {switch!r}")


class TeamVecEnv(VecEnv):
    """A VecEnv of one learner team's slots: a subclass sets its teams with :meth:`_learn`,
    plays one step in :meth:`_step` and says which env objects the slots ``indices`` are in
    :meth:`_on_envs`."""

    _actions: np.ndarray | None = None

    def _learn(
        self,
        teams: dict[str, list[str]],
        learner: str,
        opponents: OpponentSource,
        switch: Switch,
        deterministic_opponents: bool,
        check_finite: bool,
    ) -> None:
        """The teams, the one that learns (refused when it is none of them), where its
        opponents come from and how they play (see the subclasses' arguments)."""
        if learner not in teams:
            raise TeamSpecError(f"unknown learner team {learner!r}; teams: {sorted(teams)}")
        self.teams = teams
        self.learner = learner
        self.learner_agents = teams[learner]
        self.pool = opponents
        self.switch = switch
        self.deterministic_opponents = deterministic_opponents
        self.check_finite = check_finite

    def _step(self, actions: np.ndarray) -> VecEnvStepReturn:
        """One step of every slot with the learner's ``actions`` (one row per slot)."""
        raise NotImplementedError

    def _on_envs(self, fn: Callable[[Any], Any], indices: VecEnvIndices) -> list[Any]:
        """``fn(env)`` for the env object of each slot in ``indices``, one value per slot."""
        raise NotImplementedError

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        assert self._actions is not None, "step_async must be called before step_wait"
        out = self._step(self._actions)
        self._actions = None
        return out

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self._on_envs(lambda env: getattr(env, attr_name), indices)

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: VecEnvIndices = None,
        **method_kwargs: Any,
    ) -> list[Any]:
        return self._on_envs(
            lambda env: getattr(env, method_name)(*method_args, **method_kwargs), indices
        )

    def env_is_wrapped(
        self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None
    ) -> list[bool]:
        return [False for _ in self._get_indices(indices)]
