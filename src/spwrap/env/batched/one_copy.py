"""A PettingZoo ParallelEnv that is a batched core of one copy: one implementation of the rules.

A pack whose simulation is a :class:`~spwrap.env.batched.core.BatchedCore` (the ``arena``, the
example plugin package's capture the flag) makes its single env as that core with one copy
behind the PettingZoo API, so the env and the batch cannot drift apart. :class:`OneCopyEnv`
is that API: each agent's spaces (copies of the core's), ``max_cycles`` and ``np_random``
(the core's), ``reset``, and ``step`` from a dict of actions to the core's ``(1, N, ...)``
array and back, the final infos holding ``winner`` and the core's termination flag. A
subclass makes its core (:meth:`OneCopyEnv.make_core`) and adds ``metadata``, ``render`` and
its own extras.

:data:`ParallelReset` and :data:`ParallelStep` are the return types of any ParallelEnv's
``reset`` and ``step``.

``spwrap_arena.env.ArenaEnv`` and the example package's ``spwrap_capture.env.CaptureEnv`` are
two.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from pettingzoo import ParallelEnv

from spwrap.env.batched.core import RUNNING, BatchedCore
from spwrap.errors import SpwrapError

#: What a ParallelEnv's ``reset`` returns: observations and infos by agent.
ParallelReset = tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]
#: What a ParallelEnv's ``step`` returns: observations, rewards, terminations, truncations
#: and infos by agent.
ParallelStep = tuple[
    dict[str, np.ndarray],
    dict[str, float],
    dict[str, bool],
    dict[str, bool],
    dict[str, dict[str, Any]],
]


class OneCopyEnv(ParallelEnv):
    """A :class:`~spwrap.env.batched.core.BatchedCore` of one copy as a PettingZoo ParallelEnv.

    Args:
        render_mode: ``None`` or ``"rgb_array"`` (what the subclass's ``render`` draws).
        **params: the arguments of :meth:`make_core`.

    Attributes:
        core: the one-copy core that does the simulation.

    Raises:
        SpwrapError: a bad ``render_mode`` (as the subclass's :attr:`error`).
    """

    #: The error of a bad call (a pack's own :class:`~spwrap.errors.SpwrapError`).
    error: ClassVar[type[SpwrapError]] = SpwrapError
    #: The key of the final infos that holds the core's ``terminal`` flag (``"caught"``).
    terminal_info: ClassVar[str] = "terminal"

    def __init__(self, render_mode: str | None = None, **params: Any) -> None:
        if render_mode not in (None, "rgb_array"):
            raise self.error(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.core = self.make_core(**params)
        self.render_mode = render_mode
        self.possible_agents = list(self.core.agents)
        self.agents: list[str] = []
        self.observation_spaces = {
            a: copy.deepcopy(self.core.observation_space) for a in self.possible_agents
        }
        self.action_spaces = {
            a: copy.deepcopy(self.core.action_space) for a in self.possible_agents
        }
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        self._started = False

    def make_core(self, **params: Any) -> BatchedCore:
        """The one-copy core for ``params`` (the subclass's; it may keep what it validated)."""
        raise NotImplementedError

    # -------------------------------------------------------------- spaces
    def observation_space(self, agent: str) -> gym.Space:
        """The observation space of ``agent`` (the same object every call)."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gym.Space:
        """The action space of ``agent`` (the same object every call)."""
        return self.action_spaces[agent]

    @property
    def max_cycles(self) -> int:
        """Episode length limit in steps (settable, as ``parallel_api_test`` does)."""
        return self.core.max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        self.core.max_cycles = int(value)

    @property
    def np_random(self) -> np.random.Generator:
        """The generator the random starts are drawn from (seeded by ``reset(seed=...)``)."""
        return self.core.rng(0)

    # ---------------------------------------------------------------- loop
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> ParallelReset:
        """Start an episode; ``seed`` seeds :attr:`np_random`."""
        obs = self.core.reset(seed)
        self.agents = list(self.possible_agents)
        self._started = True
        return self._split(obs[0]), {a: {} for a in self.agents}

    def step(self, actions: Mapping[str, Any]) -> ParallelStep:
        """Act for every agent; a missing agent's action is zero (all zeros for a Box).

        At the end of the episode every agent's final infos hold ``winner`` (a team name, or
        ``None`` for a draw) and, under :attr:`terminal_info`, whether the env's own rule
        ended it (not the time limit); ``agents`` is then empty.
        """
        if not self._started or not self.agents:
            raise self.error("step() needs a running episode: call reset() first")
        space = self.core.action_space
        shape = tuple(space.shape or ())
        floating = space.dtype is not None and np.issubdtype(space.dtype, np.floating)
        acts = np.zeros((1, self.core.n_agents, *shape), dtype=np.float64 if floating else np.int64)
        for agent, action in actions.items():
            if agent not in self._index:
                raise self.error(f"unknown agent {agent!r}; agents: {self.possible_agents}")
            acts[0, self._index[agent]] = action if shape else np.asarray(action).item()
        obs, rewards, terminated, truncated, winner = self.core.step(acts)
        agents = self.agents
        if winner[0] == RUNNING:
            infos: dict[str, dict[str, Any]] = {a: {} for a in agents}
        else:
            final = {
                "winner": self.core.winner_names[int(winner[0])],
                self.terminal_info: bool(self.core.terminal[0]),
            }
            infos = {a: dict(final) for a in agents}
            self.agents = []
        return (
            self._split(obs[0]),
            {a: float(rewards[0, i]) for i, a in enumerate(agents)},
            {a: bool(terminated[0, i]) for i, a in enumerate(agents)},
            {a: bool(truncated[0, i]) for i, a in enumerate(agents)},
            infos,
        )

    def _split(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """Each agent's row of ``(N, D)`` observations, as a dict of copies."""
        return {a: obs[i].copy() for i, a in enumerate(self.possible_agents)}

    def close(self) -> None:
        """Nothing to release."""
