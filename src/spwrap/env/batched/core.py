"""The copy bookkeeping every batched core shares, as a base class a pack's core subclasses.

A pack's batched core (the :class:`spwrap.plugins.envpack.BatchedEnv` protocol) holds ``B``
copies of its env in arrays. Whatever its physics, each copy has its own generator, step
count, done flag, termination flag and winner code; ``reset(seed=s)`` seeds copy ``i`` with
``s + i`` (as the per-copy path seeds env ``i``); a finished copy stays frozen until
:meth:`BatchedCore.reset_copies` resets it; and ``step`` returns the same five arrays.
:class:`BatchedCore` keeps that bookkeeping in one place: a subclass sets ``agents``,
``n_agents``, the spaces and the first ``obs``, and writes what is its own:

- :meth:`BatchedCore._restart`: the start state of the copies being reset, drawn from each
  copy's :meth:`~BatchedCore.rng`;
- :meth:`BatchedCore._observe_copies`: the observations of some copies;
- ``step``: its physics and rewards, then :meth:`BatchedCore._end_copies` with the copies
  that end now (setting its ``winner`` codes) and :meth:`BatchedCore._result`.

Example:
    >>> class Coin(BatchedCore):  # a copy ends when its coin shows heads, 3 steps at most
    ...     winner_names = (None, "heads", None)
    ...     def __init__(self, n_copies):
    ...         super().__init__(n_copies)
    ...         self.agents, self.n_agents = ["a"], 1
    ...         self.obs = np.zeros((n_copies, 1, 1), dtype=np.float32)
    ...     def _restart(self, idx):
    ...         pass
    ...     def _observe_copies(self, idx):
    ...         return np.zeros((len(idx), 1, 1), dtype=np.float32)
    ...     def step(self, actions):
    ...         live = ~self.done
    ...         heads = np.array([self.rng(i).random() < 0.5 for i in range(self.n_copies)])
    ...         heads &= live
    ...         self.steps = self.steps + live
    ...         time_up = (self.steps >= 3) & live & ~heads
    ...         self._end_copies(heads, time_up)
    ...         self.winner[heads], self.winner[time_up] = 1, 2
    ...         return self._result(np.zeros((self.n_copies, 1)))
    >>> coin = Coin(2)
    >>> coin.reset(seed=0).shape
    (2, 1, 1)
    >>> coin.step(None).terminated.shape
    (2, 1)
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium.utils import seeding

from spwrap.errors import SpwrapError

#: The ``winner`` code of a copy that is still running (every core's code 0).
RUNNING = 0


class StepResult(NamedTuple):
    """What a batched core's ``step`` returns; unpacks like a tuple.

    Attributes:
        obs: ``(B, N, D)`` float32 observations after the step.
        rewards: ``(B, N)`` float64 rewards of the step (0 for a copy already finished).
        terminated: ``(B, N)`` bool, the copy ended by the env's own rule (now or earlier).
        truncated: ``(B, N)`` bool, the copy reached ``max_cycles`` without that.
        winner: ``(B,)`` int8 winner codes (:data:`RUNNING` while a copy runs), the
            indices of the core's ``winner_names``.
    """

    obs: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    winner: np.ndarray


class BatchedCore:
    """``n_copies`` copies' generators, progress and resets; a pack's core subclasses it.

    Args:
        n_copies: number of copies ``B`` (at least 1).

    Attributes:
        n_copies: ``B``.
        steps: ``(B,)`` int64 steps of each copy's episode.
        done: ``(B,)`` bool, the copy finished and waits for :meth:`reset_copies`.
        terminal: ``(B,)`` bool, the copy ended by the env's rule (a catch, a capture), not
            by the time limit.
        winner: ``(B,)`` int8 winner codes of the finished copies.
        obs: ``(B, N, D)`` the latest observations (the subclass sets the first).

    Raises:
        SpwrapError: ``n_copies`` below 1 (as the subclass's :attr:`error`).
    """

    #: The error a bad argument raises (a pack's own :class:`~spwrap.errors.SpwrapError`).
    error: ClassVar[type[SpwrapError]] = SpwrapError
    #: team name (or ``None``) of each winner code (the batched-env protocol)
    winner_names: ClassVar[tuple[str | None, ...]] = (None,)

    #: What the subclass sets: agent ids of one copy (``N``), the spaces of one agent, the
    #: episode length limit and the first observations.
    agents: list[str]
    n_agents: int
    observation_space: gym.Space
    action_space: gym.Space
    max_cycles: int
    obs: np.ndarray

    def __init__(self, n_copies: int) -> None:
        if n_copies < 1:
            raise self.error(f"n_copies must be at least 1, got {n_copies}")
        self.n_copies = n_copies
        self._rngs: list[np.random.Generator | None] = [None] * n_copies
        self.steps = np.zeros(n_copies, dtype=np.int64)
        self.done = np.zeros(n_copies, dtype=bool)
        self.terminal = np.zeros(n_copies, dtype=bool)
        self.winner = np.zeros(n_copies, dtype=np.int8)

    # ----------------------------------------------------------------- reset
    def reset(self, seed: int | None = None) -> np.ndarray:
        """Reset every copy; copy ``i`` is seeded with ``seed + i`` when ``seed`` is given.

        Returns:
            ``(B, N, D)`` observations.
        """
        return self.reset_copies(np.ones(self.n_copies, dtype=bool), seed)

    def reset_copies(
        self, mask: np.ndarray | Sequence[bool], seed: int | None = None
    ) -> np.ndarray:
        """Reset the copies where ``mask`` is true; the others keep their state.

        Args:
            mask: ``(B,)`` bool.
            seed: when given, copy ``i`` gets a new generator seeded with ``seed + i``;
                otherwise each copy goes on with its own generator.

        Returns:
            ``(B, N, D)`` observations (a new array: earlier results are not changed).
        """
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (self.n_copies,):
            raise self.error(f"mask must have shape ({self.n_copies},), got {mask.shape}")
        idx = np.flatnonzero(mask)
        for i in idx:
            if seed is not None or self._rngs[i] is None:
                self._rngs[i], _ = seeding.np_random(None if seed is None else int(seed) + int(i))
        self._restart(idx)
        self.steps[idx] = 0
        self.done[idx] = False
        self.terminal[idx] = False
        self.winner[idx] = RUNNING
        self.obs = self.obs.copy()
        self.obs[idx] = self._observe_copies(idx)
        return self.obs

    def rng(self, copy: int) -> np.random.Generator:
        """The generator of one copy (made unseeded if the copy was never reset)."""
        if self._rngs[copy] is None:
            self._rngs[copy], _ = seeding.np_random(None)
        rng = self._rngs[copy]
        assert rng is not None
        return rng

    def _restart(self, idx: np.ndarray) -> None:
        """Put the copies ``idx`` at their start state (the subclass's own part of a reset);
        each copy draws from ``self.rng(i)``, already seeded."""
        raise NotImplementedError

    def _observe_copies(self, idx: np.ndarray) -> np.ndarray:
        """``(len(idx), N, D)`` observations of the copies ``idx`` in their current state."""
        raise NotImplementedError

    # ------------------------------------------------------------------ step
    def step(self, actions: np.ndarray) -> StepResult:
        """Advance every copy that has not finished by one step (the subclass's physics)."""
        raise NotImplementedError

    def _end_copies(self, terminal: np.ndarray, time_up: np.ndarray) -> None:
        """Mark the copies that end at this step: ``terminal`` by the env's rule, ``time_up``
        by the time limit (both ``(B,)`` bool, false for copies already done). The subclass
        sets their ``winner`` codes."""
        self.terminal |= terminal
        self.done |= terminal | time_up

    def _result(self, rewards: np.ndarray) -> StepResult:
        """The :class:`StepResult` of a step: ``obs``, ``rewards`` and the done flags and
        winner codes of every copy, finished earlier or now."""
        terminated = np.repeat(self.terminal[:, None], self.n_agents, axis=1)
        truncated = np.repeat((self.done & ~self.terminal)[:, None], self.n_agents, axis=1)
        return StepResult(self.obs, rewards, terminated, truncated, self.winner.copy())
