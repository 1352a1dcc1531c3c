"""ArenaEnv: the PettingZoo ParallelEnv of the arena, a one-copy :class:`BatchedArena`.

Agents ``predator_0..`` and ``prey_0..`` all act every step with ``Box(-1, 1, (2,))`` wheel
commands ``[left, right]`` and observe the 24 values of :mod:`spwrap_arena.sensors`. An
episode ends for everyone at the first catch (``terminated``, the predators win) or after
``max_cycles`` steps (``truncated``, the prey win); the final infos of every agent then hold
``"winner": "predator" | "prey"``.

Example:
    >>> env = ArenaEnv(randomize=True)
    >>> obs, infos = env.reset(seed=3)
    >>> obs["predator_0"].shape
    (24,)
    >>> _ = env.step({a: env.action_space(a).sample() for a in env.agents})
    >>> env.trajectory["prey_0"].shape
    (2, 3)
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium
import numpy as np

from spwrap.env.batched.one_copy import OneCopyEnv, ParallelReset, ParallelStep
from spwrap_arena.batched import ArenaError, BatchedArena
from spwrap_arena.params import ArenaParams
from spwrap_arena.physics import ARENA_SIZE
from spwrap_arena.render import render_frame


class ArenaEnv(OneCopyEnv):
    """The evorobot-style predator-prey arena as a PettingZoo ParallelEnv.

    The PettingZoo side (spaces, ``max_cycles``, ``np_random``, ``reset``, ``step``) is
    :class:`~spwrap.env.batched.one_copy.OneCopyEnv`'s; this adds the poses and the render.

    Args:
        render_mode: ``None`` or ``"rgb_array"`` (a top-down ``(size, size, 3)`` uint8 image).
        render_size: side of the rendered image in pixels.
        **params: the fields of :class:`~spwrap_arena.params.ArenaParams`.

    Attributes:
        core: the one-copy :class:`BatchedArena` that does the simulation.
        params: the validated :class:`ArenaParams`.
    """

    metadata = {
        "render_modes": ["rgb_array"],
        "name": "arena_v0",
        "is_parallelizable": True,
        "render_fps": 10,
        # the walls, for spwrap's trajectory plot: (x_min, x_max), (y_min, y_max) in mm
        "trajectory_bounds": [[0.0, ARENA_SIZE], [0.0, ARENA_SIZE]],
    }

    error = ArenaError
    terminal_info = "caught"
    core: BatchedArena

    def __init__(
        self, render_mode: str | None = None, render_size: int = 512, **params: Any
    ) -> None:
        super().__init__(render_mode, **params)
        self.render_size = int(render_size)
        self.agents = list(self.possible_agents)
        self._poses: list[np.ndarray] = []

    def make_core(self, **params: Any) -> BatchedArena:
        """A one-copy :class:`BatchedArena`; keeps the validated :attr:`params`."""
        self.params = ArenaParams(**params)
        return BatchedArena(1, **self.params.model_dump())

    # ---------------------------------------------------------------- loop
    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> ParallelReset:
        """Start an episode; ``seed`` seeds :attr:`np_random` (used by ``randomize=True``)."""
        out = super().reset(seed, options)
        self._poses = [self.core.pose[0]]
        return out

    def step(self, actions: Mapping[str, Any]) -> ParallelStep:
        """Move every robot by its wheel command; a missing agent's wheels stay still."""
        out = super().step(actions)
        self._poses.append(self.core.pose[0])
        return out

    # -------------------------------------------------------------- extras
    @property
    def trajectory(self) -> dict[str, np.ndarray]:
        """Poses of the current episode: agent -> ``(T + 1, 3)`` rows of ``x, y, heading``.

        Row 0 is the start, row ``t`` the pose after step ``t``.
        """
        if not self._poses:
            return {a: np.zeros((0, 3)) for a in self.possible_agents}
        poses = np.stack(self._poses)
        return {a: poses[:, i].copy() for i, a in enumerate(self.possible_agents)}

    def set_pose(self, poses: Mapping[str, Sequence[float]]) -> dict[str, np.ndarray]:
        """Place some robots at ``(x, y, heading)`` (mm, rad) and return the new observations.

        Meant for tests and hand-made scenarios; the last trajectory row is replaced.

        Raises:
            ArenaError: an unknown agent, or a robot into a wall or another robot.
        """
        if not self._started:
            raise ArenaError("set_pose() needs a running episode: call reset() first")
        pose = self.core.pose[0]
        for agent, value in poses.items():
            if agent not in self._index:
                raise ArenaError(f"unknown agent {agent!r}; agents: {self.possible_agents}")
            pose[self._index[agent]] = value
        obs = self.core.set_pose(pose[None])
        self._poses[-1] = self.core.pose[0]
        return self._split(obs[0])

    def state(self) -> np.ndarray:
        """Global state: every robot's ``x / 3000, y / 3000, heading / pi`` (float32)."""
        pose = self.core.pose[0]
        scale = np.array([1 / 3000.0, 1 / 3000.0, 1 / np.pi])
        return (pose * scale).astype(np.float32).ravel()

    def render(self) -> np.ndarray | None:
        """Top-down ``(render_size, render_size, 3)`` uint8 image with trails, or ``None``
        when the env was made without ``render_mode="rgb_array"``."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without render_mode='rgb_array'")
            return None
        trails = np.stack(self._poses)[..., :2] if self._poses else None
        return render_frame(
            self.core.pos[0], self.core.heading[0], self.core.is_predator, self.render_size, trails
        )

    def close(self) -> None:
        """Nothing to release (rendering needs no window)."""
