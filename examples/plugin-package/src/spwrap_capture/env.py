"""CaptureEnv: the PettingZoo ParallelEnv of capture the flag, a one-copy :class:`BatchedCapture`.

Agents ``red_0..`` and ``blue_0..`` all act every step with ``Discrete(5)`` and observe the
``6K + 7`` values of :mod:`spwrap_capture.core` (the rules are there). An episode ends for
everyone at the first capture (``terminated``) or after ``max_cycles`` steps (``truncated``);
the final infos of every agent then hold ``"winner": "red" | "blue" | None`` (``None``: a
draw) and ``"captured": bool``.

Example:
    >>> env = CaptureEnv(n_red=1, n_blue=2)
    >>> obs, infos = env.reset(seed=3)
    >>> obs["red_0"].shape
    (19,)
    >>> obs, rewards, terms, truncs, infos = env.step({a: 1 for a in env.agents})
    >>> sorted(rewards)
    ['blue_0', 'blue_1', 'red_0']
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np
from pettingzoo import ParallelEnv

from spwrap_capture.core import WINNER_NAMES, BatchedCapture, CaptureError

#: Render colours: red half, blue half, red agent, blue agent, flag.
_COLOURS = np.array(
    [[250, 215, 215], [215, 225, 250], [200, 30, 30], [30, 60, 200], [250, 190, 0]], dtype=np.uint8
)


class CaptureEnv(ParallelEnv):
    """Two-team grid capture the flag as a PettingZoo ParallelEnv.

    Args:
        render_mode: ``None`` or ``"rgb_array"`` (a top-down image, 16 pixels per cell).
        **params: the fields of :class:`~spwrap_capture.params.CaptureParams`.

    Attributes:
        core: the one-copy :class:`BatchedCapture` that does the simulation.
    """

    metadata = {
        "render_modes": ["rgb_array"],
        "name": "capture_v0",
        "is_parallelizable": True,
        "render_fps": 5,
    }

    def __init__(self, render_mode: str | None = None, **params: Any) -> None:
        if render_mode not in (None, "rgb_array"):
            raise CaptureError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.core = BatchedCapture(1, **params)
        self.render_mode = render_mode
        self.possible_agents = list(self.core.agents)
        self.agents: list[str] = []
        self._index = {a: i for i, a in enumerate(self.possible_agents)}
        core_obs, core_act = self.core.observation_space, self.core.action_space
        self.observation_spaces = {
            a: gymnasium.spaces.Box(core_obs.low, core_obs.high, core_obs.shape, core_obs.dtype)
            for a in self.possible_agents
        }
        self.action_spaces = {
            a: gymnasium.spaces.Discrete(int(core_act.n)) for a in self.possible_agents
        }

    def observation_space(self, agent: str) -> gymnasium.spaces.Box:
        """The ``Box(-1, 1, (6K + 7,), float32)`` of ``agent`` (the same object every call)."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Discrete:
        """The ``Discrete(5)`` of ``agent`` (the same object every call)."""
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

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict[str, Any]]]:
        """Start an episode; ``seed`` seeds :attr:`np_random` (used by ``randomize=True``)."""
        obs = self.core.reset(seed)
        self.agents = list(self.possible_agents)
        return self._split(obs[0]), {a: {} for a in self.agents}

    def step(
        self, actions: Mapping[str, Any]
    ) -> tuple[
        dict[str, np.ndarray],
        dict[str, float],
        dict[str, bool],
        dict[str, bool],
        dict[str, dict[str, Any]],
    ]:
        """Move every agent by its action; a missing agent stays where it is."""
        if not self.agents:
            raise CaptureError("step() needs a running episode: call reset() first")
        acts = np.zeros((1, self.core.n_agents), dtype=np.int64)
        for agent, action in actions.items():
            if agent not in self._index:
                raise CaptureError(f"unknown agent {agent!r}; agents: {self.possible_agents}")
            acts[0, self._index[agent]] = np.asarray(action).item()
        obs, rewards, terminated, truncated, winner = self.core.step(acts)
        agents = self.agents
        if winner[0] == 0:
            infos: dict[str, dict[str, Any]] = {a: {} for a in agents}
        else:
            final = {
                "winner": WINNER_NAMES[int(winner[0])],
                "captured": bool(self.core.captured[0]),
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
        return {a: obs[i].copy() for i, a in enumerate(self.possible_agents)}

    def render(self) -> np.ndarray | None:
        """A ``(16 * height, 16 * width, 3)`` uint8 image, or ``None`` without
        ``render_mode="rgb_array"``."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() called without render_mode='rgb_array'")
            return None
        core, cell = self.core, 16
        p = core.params
        img = np.empty((p.height * cell, p.width * cell, 3), dtype=np.uint8)
        img[:, : core.half * cell] = _COLOURS[0]
        img[:, core.half * cell :] = _COLOURS[1]

        def paint(x: int, y: int, colour: np.ndarray, margin: int) -> None:
            row, col = (p.height - 1 - y) * cell, x * cell  # y grows upwards
            img[row + margin : row + cell - margin, col + margin : col + cell - margin] = colour

        for t in (0, 1):
            if core.carrier[0, t] < 0:
                paint(*core.bases[t], _COLOURS[4], 1)
        for i in range(core.n_agents):
            x, y = core.pos[0, i]
            carrying = core.carrier[0, 1 - core.team[i]] == i
            if carrying:  # a carrier is drawn inside a flag-coloured frame
                paint(x, y, _COLOURS[4], 2)
            paint(x, y, _COLOURS[2 + core.team[i]], 5 if carrying else 3)
        return img

    def close(self) -> None:
        """Nothing to release."""
