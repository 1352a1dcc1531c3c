"""BatchedArena: ``B`` copies of the arena stepped together with numpy array operations.

This is the one simulation core of the pack: :class:`~spwrap_arena.env.ArenaEnv` is a
``BatchedArena`` of one copy behind the PettingZoo API, so the single env and the batch cannot
drift apart. Copy ``i`` owns its own ``np.random.Generator``; ``reset(seed=s)`` seeds copy ``i``
with ``s + i``, which is exactly what ``ArenaEnv.reset(seed=s + i)`` does.

Finished copies are not reset here: they stay frozen (same state, zero rewards, the same done
flags) until the caller resets them with :meth:`BatchedArena.reset_copies`.

Example:
    >>> arena = BatchedArena(4, randomize=True)
    >>> arena.reset(seed=0).shape
    (4, 2, 24)
    >>> out = arena.step(np.zeros((4, 2, 2)))
    >>> out.rewards.shape, out.winner.tolist()
    ((4, 2), [0, 0, 0, 0])
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces

from spwrap.env.batched.core import RUNNING as RUNNING
from spwrap.env.batched.core import BatchedCore, StepResult
from spwrap.env.rewards import SURVIVAL, TERMINAL
from spwrap.errors import SpwrapError
from spwrap.plugins.predator_prey import PREDATOR_PREY_WINNERS, PREDATOR_WON, PREY_WON
from spwrap_arena.params import ArenaParams
from spwrap_arena.physics import (
    ARENA_SIZE,
    ROBOT_RADIUS,
    Pairs,
    catches,
    drive,
    inside_walls,
    overlapping,
    pair_offsets,
    resolve_contacts,
    scalar,
    wrap_angle,
)
from spwrap_arena.sensors import IR_RANGE, N_OBS, observe

#: ``winner`` codes of :class:`~spwrap.env.batched.core.StepResult` (:data:`RUNNING`,
#: :data:`PREDATOR_WON`, :data:`PREY_WON`), and the team name each stands for.
WINNER_NAMES = PREDATOR_PREY_WINNERS

#: The arena's diagonal, mm: the scale of the distance term of ``shaping``.
ARENA_DIAGONAL = float(np.hypot(ARENA_SIZE, ARENA_SIZE))

#: Spacing of the fixed starts of one team along y, mm (shrinks for big teams).
START_SPACING = 400.0
_START_TRIES = 10_000
#: Squared centre distance within which two robots feel each other on the infrared rays.
_IR_REACH2 = (2 * ROBOT_RADIUS + IR_RANGE) ** 2
_S_ONE = scalar(1.0)


class ArenaError(SpwrapError):
    """Bad input to the arena: a wrong action shape, an impossible pose."""


def agent_names(n_predators: int, n_prey: int) -> list[str]:
    """Agent ids in the env's order: ``predator_0.., prey_0..``."""
    return [f"predator_{i}" for i in range(n_predators)] + [f"prey_{i}" for i in range(n_prey)]


def fixed_starts(n_predators: int, n_prey: int) -> tuple[np.ndarray, np.ndarray]:
    """The original starts, spread along y for bigger teams.

    Predators stand on ``x = 1000`` facing +x, prey on ``x = 2000`` facing -x (heading
    ``pi``, stored wrapped as ``-pi``), centred on
    ``y = 1500`` and 400 mm apart (less for teams above 7, never under 170 mm).

    Returns:
        ``(N, 2)`` positions and ``(N,)`` headings.
    """
    pos, heading = [], []
    for n, x, h in ((n_predators, 1000.0, 0.0), (n_prey, 2000.0, np.pi)):
        spacing = min(START_SPACING, (ARENA_SIZE - 400.0) / max(n - 1, 1))
        for j in range(n):
            pos.append((x, ARENA_SIZE / 2 + (j - (n - 1) / 2) * spacing))
            heading.append(h)
    return np.array(pos, dtype=np.float64), wrap_angle(np.array(heading, dtype=np.float64))


def random_starts(
    rng: np.random.Generator, n: int, min_separation: float
) -> tuple[np.ndarray, np.ndarray]:
    """Uniform positions at least ``min_separation`` apart and uniform headings.

    Robots are placed one after another by rejection sampling; all draws come from ``rng``.

    Returns:
        ``(n, 2)`` positions and ``(n,)`` headings in ``[-pi, pi)``.

    Raises:
        ArenaError: no position was found for a robot in 10000 draws.
    """
    pos = np.empty((n, 2), dtype=np.float64)
    lim2 = min_separation**2
    for k in range(n):
        for _ in range(_START_TRIES):
            cand = rng.uniform(ROBOT_RADIUS, ARENA_SIZE - ROBOT_RADIUS, size=2)
            if k == 0 or (((pos[:k] - cand) ** 2).sum(axis=1) >= lim2).all():
                break
        else:
            raise ArenaError(
                f"found no start for robot {k} of {n} at min_separation={min_separation} mm"
            )
        pos[k] = cand
    return pos, rng.uniform(-np.pi, np.pi, size=n)


class BatchedArena(BatchedCore):
    """``n_copies`` independent arenas with the parameters of :class:`ArenaParams`.

    The copies' generators, resets and done flags are :class:`~spwrap.env.batched.core.BatchedCore`'s.

    Args:
        n_copies: number of copies ``B``.
        **params: the fields of :class:`~spwrap_arena.params.ArenaParams`.

    Attributes:
        agents: agent ids of one copy, ``predator_0.., prey_0..`` (``N`` of them).
        is_predator: ``(N,)`` bool.
        pos: ``(B, N, 2)`` centres, mm. ``heading``: ``(B, N)`` rad. ``steps``: ``(B,)``.
        done: ``(B,)`` bool, the copy finished and waits for :meth:`reset_copies`.
        caught: ``(B,)`` bool, the copy ended by a catch (the core's ``terminal``).
        winner: ``(B,)`` int8 winner codes of the finished copies.
        obs: ``(B, N, 24)`` the latest observations.
        observation_space, action_space: the spaces of one robot (the same for all).
    """

    #: team name of each ``winner`` code (the batched-env protocol of spwrap.plugins.envpack)
    winner_names = WINNER_NAMES
    error = ArenaError

    def __init__(self, n_copies: int, **params: Any) -> None:
        super().__init__(n_copies)
        self.params = ArenaParams(**params)
        p = self.params
        self.n_predators = p.n_predators
        self.agents = agent_names(p.n_predators, p.n_prey)
        self.n_agents = len(self.agents)
        self.is_predator = np.arange(self.n_agents) < p.n_predators
        self.top_speed = np.where(self.is_predator, p.predator_speed, p.prey_speed)
        self._wheel_top = np.broadcast_to(self.top_speed, (2, n_copies, self.n_agents)).copy()
        self.pairs = Pairs(self.n_agents, p.n_predators)
        self.max_cycles = p.max_cycles
        self.observation_space = spaces.Box(0.0, 1.0, (N_OBS,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._start_pos, self._start_heading = fixed_starts(p.n_predators, p.n_prey)
        self.pos = np.tile(self._start_pos, (n_copies, 1, 1))
        self.heading = np.tile(self._start_heading, (n_copies, 1))
        self._running_key: tuple[int, str] | None = None
        self._running = np.zeros(self.n_agents)
        self.obs = self._observe(self.pos, self.heading, self.steps)

    # ----------------------------------------------------------------- reset
    @property
    def caught(self) -> np.ndarray:
        """``(B,)`` bool, the copy ended by a catch (the ``terminal`` flag of the core)."""
        return self.terminal

    def _restart(self, idx: np.ndarray) -> None:
        """The fixed starts, or random ones drawn from each copy's generator."""
        if self.params.randomize:
            for i in idx:
                self.pos[i], self.heading[i] = random_starts(
                    self.rng(int(i)), self.n_agents, self.params.min_separation
                )
        else:
            self.pos[idx] = self._start_pos
            self.heading[idx] = self._start_heading

    def _observe_copies(self, idx: np.ndarray) -> np.ndarray:
        return self._observe(self.pos[idx], self.heading[idx], self.steps[idx])

    # ------------------------------------------------------------------ step
    def step(self, actions: np.ndarray) -> StepResult:
        """Advance every copy that has not finished by one step.

        Args:
            actions: ``(B, N, 2)`` wheel commands ``[left, right]`` in ``[-1, 1]`` (clipped).

        Returns:
            A :class:`StepResult`.
        """
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != (self.n_copies, self.n_agents, 2):
            raise ArenaError(
                f"actions must have shape ({self.n_copies}, {self.n_agents}, 2), "
                f"got {actions.shape}"
            )
        # ``live`` is None while every copy runs (the thesis loop resets copies as they end)
        live = ~self.done if np.count_nonzero(self.done) else None
        old = self.pos
        moved, heading = drive(old, self.heading, actions, self._wheel_top)
        offsets = pair_offsets(moved)
        d2 = self.pairs.pick(offsets[1])
        # No two robots within infrared reach (beyond contact and catch distance): no catch,
        # no contact, and the offsets serve the observations. The common case.
        apart = d2.ravel()[d2.argmin()] >= _IR_REACH2
        if apart:
            caught = np.zeros(self.n_copies, dtype=bool)
            pos = moved
        else:
            caught = catches(d2, self.pairs)
            if live is not None:
                caught &= live
            pos = resolve_contacts(old, moved, self.pairs, d2)
        # steps + live, and time_up = (steps >= max_cycles) & live & ~caught
        steps = self.steps + (1 if live is None else live)
        time_up = steps >= self.max_cycles
        if live is not None:
            time_up &= live
            pos = np.where(live[:, None, None], pos, old)
            heading = np.where(live[:, None], heading, self.heading)
        if not apart:
            time_up &= ~caught
        self.pos, self.heading, self.steps = pos, heading, steps
        if pos is moved:
            self.obs = self._observe(pos, heading, steps, offsets, near=not apart)
        else:
            self.obs = self._observe(pos, heading, steps)
        if live is None and apart and not np.count_nonzero(time_up):
            # every copy runs on: no reward but the running one, no done flag moves
            rewards = self._running_rewards()[None].repeat(self.n_copies, axis=0)
            if self.params.shaping:
                rewards += self._shaping(pos)
            stay = np.zeros((self.n_copies, self.n_agents), dtype=bool)
            return StepResult(self.obs, rewards, stay, stay.copy(), self.winner.copy())
        rewards = self._rewards(caught, time_up, steps)
        if self.params.shaping:
            rewards += self._shaping(pos)
        if live is not None:
            rewards *= live[:, None]
        self._end_copies(caught, time_up)
        self.winner[caught] = PREDATOR_WON
        self.winner[time_up] = PREY_WON
        return self._result(rewards)

    def _running_rewards(self) -> np.ndarray:
        """``(N,)`` rewards of a step where nothing ends (what :meth:`_rewards` gives then)."""
        key = (self.max_cycles, self.params.reward)
        if self._running_key != key:
            no = np.zeros(1, dtype=bool)
            self._running = self._rewards(no, no, np.ones(1, dtype=np.int64))[0]
            self._running_key = key
        return self._running

    def _shaping(self, pos: np.ndarray) -> np.ndarray:
        """``(B, N)`` distance term of ``params.shaping``: the smallest predator-prey centre
        distance of each copy over the arena's diagonal, times ``shaping``, taken from each
        predator and given to each prey (zero-sum as the thesis scheme is)."""
        near = np.sqrt(self.pairs.distances2(pos)[:, self.pairs.hunt].min(axis=1))
        term = self.params.shaping * near / ARENA_DIAGONAL
        return np.where(self.is_predator, -term[:, None], term[:, None])

    def _rewards(self, caught: np.ndarray, time_up: np.ndarray, steps: np.ndarray) -> np.ndarray:
        """``(B, N)`` rewards of one step under ``params.reward``."""
        if self.params.reward == "thesis":
            prey = np.where(caught, -TERMINAL, np.where(time_up, TERMINAL, SURVIVAL))
            pred = -prey
        else:
            prey = np.full(caught.shape, 1.0 / self.max_cycles)
            pred = np.where(caught, (self.max_cycles - steps) / self.max_cycles, 0.0)
        return np.where(self.is_predator, pred[:, None], prey[:, None])

    def _observe(
        self,
        pos: np.ndarray,
        heading: np.ndarray,
        steps: np.ndarray,
        offsets: tuple[np.ndarray, np.ndarray] | None = None,
        near: bool | None = None,
    ) -> np.ndarray:
        elapsed = np.minimum(steps / self.max_cycles, _S_ONE)
        return observe(pos, heading, self.pairs, self.n_predators, elapsed, offsets, near)

    # ----------------------------------------------------------------- poses
    @property
    def pose(self) -> np.ndarray:
        """``(B, N, 3)`` array of ``x, y, heading`` (a copy)."""
        return np.concatenate([self.pos, self.heading[..., None]], axis=-1)

    def set_pose(
        self, pose: np.ndarray, copies: np.ndarray | Sequence[int] | None = None
    ) -> np.ndarray:
        """Place the robots of some copies (for tests and hand-made scenarios).

        Args:
            pose: ``(len(copies), N, 3)`` of ``x, y, heading``.
            copies: copy indices; all copies when ``None``.

        Returns:
            ``(B, N, 24)`` observations of the new state.

        Raises:
            ArenaError: a robot would stick into a wall or into another robot.
        """
        idx = np.arange(self.n_copies) if copies is None else np.asarray(copies, dtype=np.int64)
        pose = np.asarray(pose, dtype=np.float64).reshape(len(idx), self.n_agents, 3)
        pos = pose[..., :2]
        if not inside_walls(pos).all() or overlapping(pos, self.pairs).any():
            raise ArenaError(
                f"pose puts a robot into a wall or another robot (centres must be in "
                f"[{ROBOT_RADIUS}, {ARENA_SIZE - ROBOT_RADIUS}] and {2 * ROBOT_RADIUS} mm "
                f"apart): {pos.tolist()}"
            )
        self.pos[idx] = pos
        self.heading[idx] = wrap_angle(pose[..., 2])
        self.obs = self.obs.copy()
        self.obs[idx] = self._observe_copies(idx)
        return self.obs
