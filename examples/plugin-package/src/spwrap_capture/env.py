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

from typing import Any

import gymnasium
import numpy as np

from spwrap.env.batched.one_copy import OneCopyEnv
from spwrap_capture.core import BatchedCapture, CaptureError

#: Render colours: red half, blue half, red agent, blue agent, flag.
_COLOURS = np.array(
    [[250, 215, 215], [215, 225, 250], [200, 30, 30], [30, 60, 200], [250, 190, 0]], dtype=np.uint8
)


class CaptureEnv(OneCopyEnv):
    """Two-team grid capture the flag as a PettingZoo ParallelEnv.

    The PettingZoo side (spaces, ``max_cycles``, ``np_random``, ``reset``, ``step``) is
    spwrap's :class:`~spwrap.env.batched.one_copy.OneCopyEnv`; this makes the core and draws it.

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

    error = CaptureError
    terminal_info = "captured"
    core: BatchedCapture

    def make_core(self, **params: Any) -> BatchedCapture:
        """A one-copy :class:`BatchedCapture` for ``params``."""
        return BatchedCapture(1, **params)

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
