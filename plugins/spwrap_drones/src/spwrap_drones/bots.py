"""Scripted drone opponents: ``pursuit`` and ``evasion``, computed from observation rows only.

An observation row (see :mod:`spwrap_drones.env`) holds 12 normalised values per drone, own
drone first, then the others in agent order (predators, then prey). A bot of team
``predator`` therefore finds the prey in the last ``n_prey`` blocks of its row, a bot of team
``prey`` finds the predators in the first ``n_predators`` blocks after its own.

- ``pursuit`` flies at full speed toward the nearest opponent (aiming a little ahead of it,
  never below 0.25 m).
- ``evasion`` hovers until an opponent comes within ``reaction`` m, then flies at ``speed``
  times full speed in the best of 26 directions (the axes, face and space diagonals): the
  most away from the opponents (nearer ones weigh more) that keeps it, ``LOOKAHEAD`` s
  ahead, out of the 0.6 m margin along the walls, floor and ceiling; so it slides along a
  wall and out of a corner instead of into the predator.

The knobs are pack parameters (``env.bot_reaction``, ``env.bot_speed``, ``env.bot_noise``);
their defaults make the two bots a fair match (``bench/bench_bots.py``,
``docs/env-packs/drones.md``): an evasion that flees at once from a predator of the same
speed is caught in corners every time, one that waits until the predator is 0.42 m away
is caught in about a third of the randomized starts. A random policy loses to both.

The bots output the ``vel`` action (a unit vector: speed ``max_speed``). For the ``rpm``
action type the wanted velocity goes through a stateless copy of the env's velocity
controller (:class:`spwrap_drones.control.VelocityPID` without integral), whose rotor speeds
are mapped back to the normalised rpm action. Bots keep no per-agent state; their only state
is the random generator of the exploration noise (``deterministic=False`` adds Gaussian noise
of std ``noise`` to each action, then clips to ``[-1, 1]``).

Example:
    >>> bot = DroneBot("pursuit", "predator", n_predators=1, n_prey=1)
    >>> row = np.zeros(24, dtype=np.float32)
    >>> row[12] = 0.5  # the prey is ahead on +x
    >>> bot.act(row[None], deterministic=True).round(3)
    array([[1., 0., 0.]], dtype=float32)
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pybullet as p

from spwrap.errors import ConfigError
from spwrap.plugins.predator_prey import BOT_MODES, BOT_TEAMS, check_bot, unit_rows
from spwrap_drones.control import VelocityPID
from spwrap_drones.crazyflie import CF2X
from spwrap_drones.env import ANG_VEL_SCALE, LIN_VEL_SCALE

MODES, TEAMS = BOT_MODES, BOT_TEAMS
WALL_MARGIN = 0.6
"""Distance (m) from a wall, the floor or the ceiling at which ``evasion`` starts to turn."""
LEAD_TIME = 0.3
"""How far ahead (s) ``pursuit`` aims along the target's velocity."""
MIN_ALTITUDE = 0.25
"""``pursuit`` never aims lower than this (m)."""
REACTION = 0.42
"""Distance (m) of the nearest opponent below which ``evasion`` starts to fly."""
SPEED = 1.0
"""Fraction of full speed at which ``evasion`` flies."""
LOOKAHEAD = 0.5
"""How far ahead (s at full speed) ``evasion`` checks each direction against the margin."""
_GRID = np.array(
    [
        (x, y, z)
        for x in (-1, 0, 1)
        for y in (-1, 0, 1)
        for z in (-1, 0, 1)
        if (x, y, z) != (0, 0, 0)
    ],
    dtype=np.float64,
)
_HEADINGS = _GRID / np.linalg.norm(_GRID, axis=1, keepdims=True)


class DroneBot:
    """A scripted pursuer or evader for a batch of observation rows.

    Args:
        mode: ``"pursuit"`` or ``"evasion"``.
        team: ``"predator"`` or ``"prey"``: whose rows the bot gets.
        n_predators: predators in the env.
        n_prey: prey in the env.
        box_size: arena extent ``(X, Y, Z)``, m.
        action: the env's action type, ``"vel"`` or ``"rpm"``.
        rpm_range: the env's ``rpm_range`` (for ``action="rpm"``).
        control_hz: the env's control rate (for ``action="rpm"``).
        noise: std of the Gaussian noise added when ``deterministic=False``.
        seed: seed of the noise generator.
        reaction: distance (m) below which ``evasion`` starts to fly.
        speed: fraction of full speed at which ``evasion`` flies.
    """

    def __init__(
        self,
        mode: str,
        team: str,
        n_predators: int = 1,
        n_prey: int = 1,
        box_size: Sequence[float] = (3.0, 3.0, 2.0),
        action: str = "vel",
        rpm_range: float = 0.05,
        control_hz: int = 48,
        noise: float = 0.1,
        seed: int = 0,
        reaction: float = REACTION,
        speed: float = SPEED,
    ) -> None:
        check_bot("drone", mode, team)
        self.mode = mode
        self.team = team
        self.n_drones = n_predators + n_prey
        if team == "predator":
            first = n_predators  # blocks: own, other predators, prey
            self._opponents = list(range(first, first + n_prey))
        else:
            self._opponents = list(range(1, 1 + n_predators))
        hx, hy, hz = (s / 2 for s in box_size)
        self._scale = np.array([hx, hy, hz])
        self._offset = np.array([0.0, 0.0, hz])
        self._low = np.array([-hx, -hy, 0.0])
        self._high = np.array([hx, hy, 2 * hz])
        self.action = action
        self.rpm_range = rpm_range
        self.noise = noise
        self.reaction = reaction
        self.speed = speed
        self._rng = np.random.default_rng(seed)
        self._pid = VelocityPID(1, 1.0 / control_hz, CF2X, integral=False)

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """One action row per observation row (float32, in ``[-1, 1]``)."""
        rows = np.asarray(obs, dtype=np.float64).reshape(len(obs), -1)
        if rows.shape[1] != 12 * self.n_drones:
            raise ConfigError(
                f"drone bot expects observation rows of {12 * self.n_drones} values "
                f"({self.n_drones} drones), got {rows.shape[1]}"
            )
        drones = rows.reshape(len(rows), self.n_drones, 12)
        pos = drones[:, :, 0:3] * self._scale + self._offset
        vel = drones[:, :, 6:9] * LIN_VEL_SCALE
        own = pos[:, 0]
        opp = pos[:, self._opponents]
        if self.mode == "pursuit":
            wanted = self._pursue(own, opp, vel[:, self._opponents])
        else:
            wanted = self._evade(own, opp)
        if self.action == "rpm":
            actions = np.array([self._rpm_action(d, w) for d, w in zip(drones, wanted)])
        else:
            actions = wanted
        if not deterministic and self.noise > 0:
            actions = actions + self._rng.normal(0.0, self.noise, actions.shape)
        return np.clip(actions, -1.0, 1.0).astype(np.float32)

    def _pursue(self, own: np.ndarray, opp: np.ndarray, opp_vel: np.ndarray) -> np.ndarray:
        """Unit vectors toward a point ahead of each row's nearest opponent."""
        gaps = np.linalg.norm(opp - own[:, None], axis=-1)
        nearest = gaps.argmin(axis=1)
        idx = np.arange(len(own))
        target = opp[idx, nearest] + LEAD_TIME * opp_vel[idx, nearest]
        target[:, 2] = np.maximum(target[:, 2], MIN_ALTITUDE)
        return unit_rows(target - own)

    def _evade(self, own: np.ndarray, opp: np.ndarray) -> np.ndarray:
        """The best of :data:`_HEADINGS` away from the opponents, scored against the margin
        along the box's faces ``LOOKAHEAD`` ahead; zero (hover) while nobody is near."""
        away = own[:, None] - opp
        dist = np.maximum(np.linalg.norm(away, axis=-1, keepdims=True), 1e-6)
        flee = unit_rows((away / dist**2).sum(axis=1))
        ahead = own[:, None, :] + LOOKAHEAD * _HEADINGS[None]
        near_low = np.clip(WALL_MARGIN - (ahead - self._low), 0.0, None)
        near_high = np.clip(WALL_MARGIN - (self._high - ahead), 0.0, None)
        crowding = (near_low + near_high).sum(axis=2) / WALL_MARGIN
        score = flee @ _HEADINGS.T - 2.0 * crowding
        wanted = self.speed * _HEADINGS[score.argmax(axis=1)]
        wanted[dist.min(axis=1)[:, 0] > self.reaction] = 0.0
        return wanted

    def _rpm_action(self, drones: np.ndarray, wanted: np.ndarray) -> np.ndarray:
        """The normalised rpm action that steers the own drone toward ``wanted`` (a unit
        vector of the ``vel`` action; the speed is taken as 1 m/s)."""
        own = drones[0]
        rpy = tuple(own[3:6] * math.pi)
        rot = p.getMatrixFromQuaternion(p.getQuaternionFromEuler(rpy))
        vel = own[6:9] * LIN_VEL_SCALE
        rates = own[9:12] * ANG_VEL_SCALE
        thrusts = self._pid.thrusts(0, rpy, rot, vel, rates, *wanted)
        hover = CF2X.hover_rpm
        rpms = np.sqrt(np.asarray(thrusts) / CF2X.kf)
        return (rpms / hover - 1.0) / self.rpm_range
