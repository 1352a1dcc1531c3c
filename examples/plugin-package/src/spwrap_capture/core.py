"""BatchedCapture: ``B`` copies of grid capture the flag, stepped with numpy array operations.

This is the one simulation core of the package: :class:`~spwrap_capture.env.CaptureEnv` is a
``BatchedCapture`` of one copy behind the PettingZoo API, so the env and the batch cannot drift
apart. It implements spwrap's :class:`~spwrap.BatchedEnv` protocol, so spwrap trains on it
with no Python loop over copies.

Rules of one copy:

- A ``width x height`` grid; red owns the columns ``x < width / 2``, blue the others. A team's
  base, where its flag is at home and where its tagged agents restart, is the middle cell of its
  back column: red ``(0, height // 2)``, blue ``(width - 1, height // 2)``.
- Every step every agent moves one cell or stays, in its own frame (``Discrete(5)``: 0 stay,
  1 forward, towards the enemy base, 2 back, 3 up, 4 down); walls clip. Agents may share cells.
- Tag: an agent in the enemy half on the same cell as an enemy (after the moves) goes back to
  its base; if it carried the enemy flag, the flag goes home.
- Pickup: an agent on the enemy base while the enemy flag is home takes it (the lowest index
  of several).
- Capture: a carrier that reaches its own half wins for its team (``terminated``); both teams
  capturing in one step is a draw. After ``max_cycles`` steps the episode is a draw
  (``truncated``).

Rewards are shared by a team and zero-sum between the teams: a capture +1 / -1, a pickup
``+p / -p``, a tagged carrier ``-p / +p`` (``p = pickup_reward``).

Observations, all in the agent's own frame (blue sees the grid mirrored in x, so both teams
attack towards +x) and scaled to ``[0, 1]``, with ``K = max(n_red, n_blue)``:
``[x, y, carrying]`` of itself, ``[x, y, taken]`` of its own flag and of the enemy flag,
``[x, y, carrying]`` of each teammate (``K - 1`` slots) and of each enemy (``K`` slots), in
index order, ``-1`` in unused slots, then the elapsed fraction of ``max_cycles``: ``6K + 7``
values.

The copies' bookkeeping is spwrap's :class:`~spwrap.env.batched.core.BatchedCore`, which
``BatchedCapture`` subclasses: copy ``i`` owns its own generator; ``reset(seed=s)`` seeds copy
``i`` with ``s + i``, which is what ``CaptureEnv.reset(seed=s + i)`` does; a finished copy
stays frozen (same state, zero rewards, the same done flags) until ``reset_copies`` resets it.
The core writes only its rules: the start state (``_restart``), the observations
(``_observe_copies``) and ``step``.

Example:
    >>> core = BatchedCapture(4, n_red=2, n_blue=3)
    >>> core.reset(seed=0).shape
    (4, 5, 25)
    >>> out = core.step(np.zeros((4, 5), dtype=np.int64))
    >>> out.rewards.shape, out.winner.tolist()
    ((4, 5), [0, 0, 0, 0])
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from spwrap import SpwrapError
from spwrap.env.batched.core import RUNNING as RUNNING
from spwrap.env.batched.core import BatchedCore, StepResult
from spwrap_capture.params import CaptureParams

#: Winner codes of :class:`StepResult` (:data:`RUNNING` is spwrap's 0), and the team name each
#: stands for (``None``: running or a draw), as spwrap's ``BatchedEnv.winner_names`` wants them.
RED_WON, BLUE_WON, DRAW = 1, 2, 3
WINNER_NAMES: tuple[str | None, ...] = (None, "red", "blue", None)
TEAMS = ("red", "blue")

#: Own-frame action -> (forward, up) steps.
MOVES = np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1]], dtype=np.int64)


class CaptureError(SpwrapError):
    """Bad input to capture the flag: a wrong action shape or value, a bad mask."""


def agent_names(n_red: int, n_blue: int) -> list[str]:
    """Agent ids in the env's order: ``red_0.., blue_0..``."""
    return [f"red_{i}" for i in range(n_red)] + [f"blue_{i}" for i in range(n_blue)]


def observation_size(n_red: int, n_blue: int) -> int:
    """Length of one agent's observation, ``6 * max(n_red, n_blue) + 7``."""
    return 6 * max(n_red, n_blue) + 7


class BatchedCapture(BatchedCore):
    """``n_copies`` independent games with the parameters of :class:`CaptureParams`.

    Args:
        n_copies: number of copies ``B``.
        **params: the fields of :class:`~spwrap_capture.params.CaptureParams`.

    Attributes:
        agents: agent ids of one copy, ``red_0.., blue_0..`` (``N`` of them).
        team: ``(N,)`` 0 for red, 1 for blue.
        pos: ``(B, N, 2)`` int cells ``(x, y)`` in the absolute (red) frame.
        carrier: ``(B, 2)`` the agent holding team ``t``'s flag, ``-1`` when it is home.
        steps, done, captured, winner: ``(B,)`` per-copy progress (``captured``: the core's
            ``terminal``, the copy ended by a capture).
        obs: ``(B, N, 6K + 7)`` the latest observations.
        observation_space, action_space: the spaces of one agent (the same for all).
    """

    #: team name of each winner code (the BatchedEnv protocol of spwrap)
    winner_names = WINNER_NAMES
    #: the error of a bad argument (``n_copies``, the mask of ``reset_copies``)
    error = CaptureError

    def __init__(self, n_copies: int, **params: Any) -> None:
        super().__init__(n_copies)
        self.params = p = CaptureParams(**params)
        self.agents = agent_names(p.n_red, p.n_blue)
        self.n_agents = n = len(self.agents)
        self.team = np.array([0] * p.n_red + [1] * p.n_blue, dtype=np.int64)
        self.forward = np.where(self.team == 0, 1, -1)
        self.half = p.width // 2
        self.bases = np.array([[0, p.height // 2], [p.width - 1, p.height // 2]], dtype=np.int64)
        self.max_cycles = p.max_cycles
        self.observation_space = spaces.Box(
            -1.0, 1.0, (observation_size(p.n_red, p.n_blue),), np.float32
        )
        self.action_space = spaces.Discrete(len(MOVES))
        k = max(p.n_red, p.n_blue)
        self._enemies = self.team[:, None] != self.team[None, :]
        self._mates = np.full((n, k - 1), -1, dtype=np.int64)
        self._opps = np.full((n, k), -1, dtype=np.int64)
        for i in range(n):
            mates = [j for j in range(n) if j != i and not self._enemies[i, j]]
            opps = [j for j in range(n) if self._enemies[i, j]]
            self._mates[i, : len(mates)] = mates
            self._opps[i, : len(opps)] = opps
        self._start = self._fixed_starts()
        self.pos = np.tile(self._start, (n_copies, 1, 1))
        self.carrier = np.full((n_copies, 2), -1, dtype=np.int64)
        self.obs = self._observe()

    # ----------------------------------------------------------------- reset
    def _fixed_starts(self) -> np.ndarray:
        """The back column of each team, agents spread over the rows."""
        p = self.params
        cells = []
        for n, x in ((p.n_red, 0), (p.n_blue, p.width - 1)):
            cells += [(x, int((j + 0.5) * p.height / n)) for j in range(n)]
        return np.array(cells, dtype=np.int64)

    def _random_starts(self, rng: np.random.Generator) -> np.ndarray:
        """Uniform cells in each agent's own half, drawn from ``rng``."""
        p = self.params
        x = rng.integers(0, self.half, size=self.n_agents)
        y = rng.integers(0, p.height, size=self.n_agents)
        return np.stack([np.where(self.team == 0, x, p.width - 1 - x), y], axis=1)

    def _restart(self, idx: np.ndarray) -> None:
        """Fixed or random starts (from each copy's generator); both flags home."""
        for i in idx:
            self.pos[i] = self._random_starts(self.rng(i)) if self.params.randomize else self._start
        self.carrier[idx] = -1

    def _observe_copies(self, idx: np.ndarray) -> np.ndarray:
        return self._observe()[idx]

    @property
    def captured(self) -> np.ndarray:
        """``(B,)`` bool, the copy ended by a capture (the ``terminal`` flag of the core)."""
        return self.terminal

    # ------------------------------------------------------------------ step
    def step(self, actions: np.ndarray) -> StepResult:
        """Advance every copy that has not finished by one step.

        Args:
            actions: ``(B, N)`` integers in ``0..4`` (see the module docstring).

        Returns:
            A :class:`StepResult`.
        """
        acts = np.asarray(actions)
        if acts.shape != (self.n_copies, self.n_agents):
            raise CaptureError(
                f"actions must have shape ({self.n_copies}, {self.n_agents}), got {acts.shape}"
            )
        if acts.size and (
            not np.all(acts == np.round(acts)) or acts.min() < 0 or acts.max() >= len(MOVES)
        ):
            raise CaptureError(
                f"actions must be integers in 0..{len(MOVES) - 1}, got {np.unique(acts).tolist()}"
            )
        p = self.params
        copies = np.arange(self.n_copies)
        live = ~self.done
        move = MOVES[acts.astype(np.int64)] * live[:, None, None]
        delta = np.stack([move[..., 0] * self.forward, move[..., 1]], axis=-1)
        pos = np.clip(self.pos + delta, 0, [p.width - 1, p.height - 1])
        own_half = (pos[..., 0] < self.half) == (self.team == 0)
        same_cell = (pos[:, :, None, :] == pos[:, None, :, :]).all(axis=-1)
        tagged = (same_cell & self._enemies).any(axis=-1) & ~own_half & live[:, None]
        pos = np.where(tagged[..., None], self.bases[self.team], pos)
        carrier = self.carrier.copy()
        gain = np.zeros((self.n_copies, 2))  # this step's gain of each team, before zero-sum
        scored = np.zeros((self.n_copies, 2), dtype=bool)
        for t in (0, 1):  # team t's flag, attacked by team u
            u = 1 - t
            held = carrier[:, t] >= 0
            lost = held & tagged[copies, np.maximum(carrier[:, t], 0)]
            carrier[lost, t] = -1
            gain[lost, t] += p.pickup_reward
            on_base = ((pos == self.bases[t]).all(axis=-1) & (self.team == u)) & live[:, None]
            take = (carrier[:, t] < 0) & on_base.any(axis=1)
            carrier[take, t] = on_base.argmax(axis=1)[take]
            gain[take, u] += p.pickup_reward
            held = carrier[:, t] >= 0
            x = pos[copies, np.maximum(carrier[:, t], 0), 0]
            scored[:, u] = held & live & ((x < self.half) if u == 0 else (x >= self.half))
        gain += scored
        captured = scored.any(axis=1)
        steps = self.steps + live
        time_up = (steps >= self.max_cycles) & live & ~captured
        rewards = (gain - gain[:, ::-1])[:, self.team] * live[:, None]
        self.pos, self.carrier, self.steps = pos, carrier, steps
        self._end_copies(captured, time_up)
        self.winner[scored[:, 0] & ~scored[:, 1]] = RED_WON
        self.winner[scored[:, 1] & ~scored[:, 0]] = BLUE_WON
        self.winner[(scored[:, 0] & scored[:, 1]) | time_up] = DRAW
        self.obs = self._observe()
        return self._result(rewards)

    # ----------------------------------------------------------- observation
    def _observe(self) -> np.ndarray:
        """``(B, N, 6K + 7)`` observations of the current state (see the module docstring)."""
        p = self.params
        b, n = self.n_copies, self.n_agents
        held = self.carrier >= 0
        at = np.take_along_axis(self.pos, np.maximum(self.carrier, 0)[..., None], axis=1)
        flags = np.where(held[..., None], at, self.bases[None])  # (B, 2, 2) cells of the flags
        carrying = self.carrier[:, 1 - self.team] == np.arange(n)  # (B, N)
        scale = np.array([p.width - 1, max(p.height - 1, 1)], dtype=np.float64)
        pad = np.full((b, 1, 3), -1.0)
        frames = []
        for t in (0, 1):  # each team's own frame: blue sees x mirrored

            def view(cells: np.ndarray, t: int = t) -> np.ndarray:
                x = cells[..., 0] if t == 0 else p.width - 1 - cells[..., 0]
                return np.stack([x, cells[..., 1]], axis=-1) / scale

            agents = np.concatenate([view(self.pos), carrying[..., None]], axis=-1)
            frames.append(
                (
                    np.concatenate([agents, pad], axis=1),
                    np.concatenate([view(flags), held[..., None]], axis=-1),
                )
            )
        elapsed = np.minimum(self.steps / self.max_cycles, 1.0)[:, None]
        out = np.empty((b, n, self.observation_space.shape[0]), dtype=np.float32)
        for i in range(n):
            t = int(self.team[i])
            agents, flag = frames[t]  # agents[:, -1] is the pad row of unused slots
            out[:, i] = np.concatenate(
                [
                    agents[:, i],
                    flag[:, t],
                    flag[:, 1 - t],
                    agents[:, self._mates[i]].reshape(b, -1),
                    agents[:, self._opps[i]].reshape(b, -1),
                    elapsed,
                ],
                axis=1,
            )
        return out
