"""Scripted opponents of ``mpe_tag``, acting only from simple_tag's observation rows.

An observation row of simple_tag (full observability) is ``[own velocity (2), own position
(2), landmark positions relative to it (2 per obstacle), the other agents' positions
relative to it (2 each, in the world's order: predators ``adversary_*`` first, then prey
``agent_*``, without itself), the other prey's velocities (2 each)]``. So a predator sees
every prey's position and velocity, a prey sees the predators' positions only.

* ``pursuit`` (the predators' reference) heads for the nearest opponent, aimed ``lead``
  seconds ahead along its velocity when the row has it, and brakes against its own drift.
* ``evasion`` (the prey's reference) keeps still until an opponent comes within
  ``reaction``, then thrusts at ``speed`` times full thrust in the best of 16 headings: the
  most away from the opponents (nearer ones weigh more) that keeps it, ``LOOKAHEAD`` ahead,
  out of a ``MARGIN`` inside the square of half side ``bound``, so it slides along the edge
  and out of a corner rather than into the predator. There are no walls in MPE, and a prey
  that flies off to infinity (simple_tag's own reward punishes that; the thesis reward does
  not) is never caught by the slower predator.

The knobs are pack parameters (``env.bot_reaction``, ``env.bot_speed``, ``env.bot_bound``,
``env.bot_lead``, ``env.bot_noise``: :class:`~spwrap_mpe.tag.MpeTagParams`); their defaults
make the two bots a fair match (``bench/bench_bots.py``, ``docs/env-packs/mpe_tag.md``). A
random policy loses to both.

A bot outputs simple_tag's continuous action ``[no-op, -x, +x, -y, +y]`` in ``[0, 1]``, or
with ``continuous_actions=false`` the one of the five discrete moves nearest to its wanted
direction. Bots keep no per-agent state; with ``deterministic=False`` they add Gaussian
noise of std ``noise`` from their own seeded generator to the wanted direction.

Example:
    >>> bot = MpeBot("pursuit", "predator")
    >>> row = np.zeros((1, 8), np.float32); row[0, 4] = 0.5  # the prey is 0.5 to the right
    >>> bot.act(row, deterministic=True).round(2).tolist()
    [[0.0, 0.0, 1.0, 0.0, 0.0]]
"""

from __future__ import annotations

import numpy as np

from spwrap.errors import ConfigError
from spwrap.plugins.predator_prey import BOT_MODES, BOT_TEAMS, check_bot, unit_rows

MODES, TEAMS = BOT_MODES, BOT_TEAMS
#: Defaults of the knobs (the pack parameters ``bot_*``).
REACTION = 0.45
SPEED = 1.0
BOUND = 1.0
LEAD = 0.3
NOISE = 0.1
#: Width of the band inside the bound square that evasion keeps out of (looking ahead).
MARGIN = 0.3
#: How strongly the bots brake against their own velocity (per unit of velocity).
BRAKE = 0.5
#: Directions ``evasion`` chooses from, how far ahead it looks, and how much a step out of
#: the bound square costs against one unit of flight.
HEADINGS = 16
LOOKAHEAD = 0.4
OUT_WEIGHT = 2.0
_ANGLES = np.arange(HEADINGS) * (2 * np.pi / HEADINGS)
_HEADINGS = np.stack([np.cos(_ANGLES), np.sin(_ANGLES)], axis=1)


class MpeBot:
    """A scripted pursuer or evader for a batch of simple_tag observation rows.

    Args:
        mode: ``"pursuit"`` or ``"evasion"``.
        team: ``"predator"`` or ``"prey"``: whose rows the bot gets.
        n_predators: predators in the env.
        n_prey: prey in the env.
        num_obstacles: landmarks in the env.
        continuous: whether the env has continuous actions.
        reaction: distance below which ``evasion`` starts to run.
        speed: fraction of full thrust at which ``evasion`` runs.
        bound: half side of the square ``evasion`` keeps to.
        lead: seconds ahead of the opponent's velocity ``pursuit`` aims.
        noise: std of the direction noise when ``deterministic=False``.
        seed: seed of the noise generator.
    """

    def __init__(
        self,
        mode: str,
        team: str,
        n_predators: int = 1,
        n_prey: int = 1,
        num_obstacles: int = 0,
        continuous: bool = True,
        reaction: float = REACTION,
        speed: float = SPEED,
        bound: float = BOUND,
        lead: float = LEAD,
        noise: float = NOISE,
        seed: int = 0,
    ) -> None:
        check_bot("mpe_tag", mode, team)
        self.mode, self.team = mode, team
        self.continuous = continuous
        self.reaction, self.speed, self.bound = reaction, speed, bound
        self.lead, self.noise = lead, noise
        others = 2 * num_obstacles + 4
        if team == "predator":
            self._opponents = [others + 2 * (n_predators - 1 + j) for j in range(n_prey)]
            first_vel = others + 2 * (n_predators + n_prey - 1)
            self._velocities: list[int] | None = [first_vel + 2 * j for j in range(n_prey)]
            self.width = first_vel + 2 * n_prey
        else:
            self._opponents = [others + 2 * j for j in range(n_predators)]
            self._velocities = None  # a prey row holds no predator velocities
            self.width = others + 2 * (n_predators + n_prey - 1) + 2 * (n_prey - 1)
        self._rng = np.random.default_rng(seed)

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """One action per observation row: ``(R, 5)`` float32, or ``(R,)`` int64 moves."""
        rows = np.asarray(obs, dtype=np.float64).reshape(len(obs), -1)
        if rows.shape[1] != self.width:
            raise ConfigError(
                f"mpe_tag bot {self.mode!r} of team {self.team!r} expects observation rows "
                f"of {self.width} values, got {rows.shape[1]}"
            )
        vel, pos = rows[:, 0:2], rows[:, 2:4]
        rel = np.stack([rows[:, i : i + 2] for i in self._opponents], axis=1)
        if self.mode == "pursuit":
            opp_vel = None
            if self._velocities is not None:
                opp_vel = np.stack([rows[:, i : i + 2] for i in self._velocities], axis=1)
            wanted = self._pursue(vel, rel, opp_vel)
        else:
            wanted = self._evade(vel, pos, rel)
        if not deterministic and self.noise > 0:
            wanted = wanted + self._rng.normal(0.0, self.noise, wanted.shape)
        return self._action(wanted)

    def _pursue(self, vel: np.ndarray, rel: np.ndarray, opp_vel: np.ndarray | None) -> np.ndarray:
        """Thrust toward a point ahead of each row's nearest opponent, braking the drift."""
        idx = np.arange(len(rel))
        nearest = np.linalg.norm(rel, axis=-1).argmin(axis=1)
        target = rel[idx, nearest]
        if opp_vel is not None:
            target = target + self.lead * opp_vel[idx, nearest]
        return unit_rows(unit_rows(target) - BRAKE * _cross(vel, target))

    def _evade(self, vel: np.ndarray, pos: np.ndarray, rel: np.ndarray) -> np.ndarray:
        """Thrust away from the opponents once one is within ``reaction``, the best of
        :data:`HEADINGS` directions: most away from them, least out of the bound square
        ``LOOKAHEAD`` ahead (so it slides along an edge and out of a corner rather than
        into the predator); none while nobody is near."""
        dist = np.maximum(np.linalg.norm(rel, axis=-1, keepdims=True), 1e-6)
        flee = unit_rows(-(rel / dist**2).sum(axis=1))
        ahead = pos[:, None, :] + LOOKAHEAD * _HEADINGS[None]
        out = np.clip(np.abs(ahead) - (self.bound - MARGIN), 0.0, None).sum(axis=2)
        score = _HEADINGS @ flee.T - (OUT_WEIGHT / MARGIN) * out.T
        wanted = self.speed * _HEADINGS[score.argmax(axis=0)]
        calm = dist.min(axis=1)[:, 0] > self.reaction
        wanted[calm] = 0.0
        return wanted

    def _action(self, wanted: np.ndarray) -> np.ndarray:
        """simple_tag's action for each wanted thrust vector (length at most 1)."""
        wanted = np.clip(wanted, -1.0, 1.0)
        if not self.continuous:
            # moves: 0 none, 1 -x, 2 +x, 3 -y, 4 +y
            axis = np.abs(wanted).argmax(axis=1)
            sign = np.take_along_axis(wanted, axis[:, None], axis=1)[:, 0]
            move = 1 + 2 * axis + (sign > 0)
            return np.where(np.abs(sign) < 1e-3, 0, move).astype(np.int64)
        x, y = wanted[:, 0], wanted[:, 1]
        zero = np.zeros_like(x)
        out = np.stack(
            [zero, np.maximum(-x, 0), np.maximum(x, 0), np.maximum(-y, 0), np.maximum(y, 0)],
            axis=1,
        )
        return out.astype(np.float32)


def _cross(vel: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The part of ``vel`` across the direction of ``target`` (the drift to brake)."""
    along = unit_rows(target)
    return vel - (vel * along).sum(axis=1, keepdims=True) * along
