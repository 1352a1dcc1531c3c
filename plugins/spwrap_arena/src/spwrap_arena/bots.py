"""Scripted opponents of the arena, acting only from the 24 observation values of a robot.

* :class:`PursuitBot` (``"pursuit"``, the predators' reference): turns toward the bearing of
  the strongest camera sector and drives at it, slowing down to turn when the target is
  behind.
* :class:`EvasionBot` (``"evasion"``, the prey's reference): keeps still until the opponent
  comes within ``reaction`` mm (read from the opponent's angular size, observation 16), then
  runs away from it at ``speed`` times its top speed, pushed off walls and robots by the
  infrared rays and pulled back toward the dark centre by the ground sensors once it strays
  far out.

The knobs are pack parameters (``env.bot_reaction``, ``env.bot_speed``, ``env.bot_turn_gain``,
``env.bot_noise``: :class:`~spwrap_arena.params.ArenaPackParams`). Their defaults make the two
bots a fair match (``bench/bench_bots.py``, ``docs/env-packs/arena.md``): a prey that flees
at once at full speed is never caught by the slower pursuit, so the evasion bot waits, and
it reacts late enough that the pursuit catches it in about a quarter of the randomized
starts. A random policy loses to both.

Both work for either team (the camera always shows the other team). They keep no per-agent
state; with ``deterministic=False`` Gaussian noise of std ``noise`` from their own seeded
generator is added to the wheel commands.

Example:
    >>> import gymnasium, numpy as np
    >>> obs_space = gymnasium.spaces.Box(0, 1, (24,), np.float32)
    >>> act_space = gymnasium.spaces.Box(-1, 1, (2,), np.float32)
    >>> bot = pursuit("predator", obs_space, act_space, seed=0)
    >>> cam = np.zeros((1, 24), np.float32); cam[0, 8] = 1.0   # prey straight ahead
    >>> bot.act(cam, deterministic=True).tolist()
    [[1.0, 1.0]]
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium.utils import seeding

from spwrap.errors import ConfigError
from spwrap_arena.physics import ROBOT_RADIUS
from spwrap_arena.sensors import CAMERA, CENTRE, GROUND, GROUND_SLOTS, IR, N_OBS, RING, SIZE

#: Wheel difference per radian of bearing error (about half the error is turned per step).
TURN_GAIN = 0.65
#: Standard deviation of the wheel noise when ``deterministic=False``.
NOISE = 0.05
#: Centre distance (mm) of the opponent at which the evasion bot starts to run.
REACTION = 300.0
#: Fraction of its top wheel speed at which the evasion bot runs.
SPEED = 1.0

_RING_XY = np.stack([np.cos(RING), np.sin(RING)], axis=1)
_GROUND_XY = _RING_XY[GROUND_SLOTS]


def camera_bearing(camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bearing of the strongest opponent from camera activations.

    The strongest unit ``k`` reads ``1 - |offset| / 45 deg``; the larger of its two
    neighbours tells on which side of the sector centre the opponent is.

    Args:
        camera: ``(R, 8)`` camera activations (observation columns 8-15).

    Returns:
        ``(R,)`` bearings in rad relative to the heading, and ``(R,)`` bool ``seen``.
    """
    rows = np.arange(camera.shape[0])
    k = camera.argmax(axis=1)
    peak = camera[rows, k]
    left = camera[rows, (k + 1) % 8]
    right = camera[rows, (k - 1) % 8]
    side = np.where(left >= right, 1.0, -1.0)
    bearing = (k + side * (1.0 - peak)) * (np.pi / 4)
    return (bearing + np.pi) % (2 * np.pi) - np.pi, peak > 0


def size_reading(distance: float) -> float:
    """The angular-size observation (column 16) of an opponent ``distance`` mm away."""
    if distance <= ROBOT_RADIUS:
        return 1.0
    return min(float(2.0 * np.arcsin(ROBOT_RADIUS / distance) / (np.pi / 3)), 1.0)


def steer(bearing: np.ndarray, turn_gain: float = TURN_GAIN) -> np.ndarray:
    """Wheel commands that turn toward ``bearing`` and drive forward when it is ahead.

    Args:
        bearing: ``(R,)`` wanted direction relative to the heading, rad.
        turn_gain: wheel difference per radian of bearing error.

    Returns:
        ``(R, 2)`` ``[left, right]`` in ``[-1, 1]``, scaled so the larger one has size 1
        when they would leave the range.
    """
    turn = np.clip(turn_gain * bearing, -1.0, 1.0)
    forward = np.clip(np.cos(bearing), 0.0, 1.0)
    wheels = np.stack([forward - turn, forward + turn], axis=1)
    top = np.maximum(np.abs(wheels).max(axis=1, keepdims=True), 1.0)
    return wheels / top


class ScriptedBot:
    """Base of the scripted bots: shape checks, noise, the ``act`` of the Opponent protocol.

    Args:
        team: the team it plays (informational; the camera always shows the other team).
        observation_space: must be the arena's ``(24,)`` Box.
        action_space: must be the arena's ``(2,)`` Box.
        seed: seeds the noise generator.
        turn_gain: wheel difference per radian of bearing error.
        noise: std of the wheel noise when ``deterministic=False``.
    """

    name = ""

    def __init__(
        self,
        team: str,
        observation_space: gymnasium.Space,
        action_space: gymnasium.Space,
        seed: int,
        turn_gain: float = TURN_GAIN,
        noise: float = NOISE,
    ) -> None:
        if getattr(observation_space, "shape", None) != (N_OBS,):
            raise ConfigError(
                f"scripted bot {self.name!r} needs the arena's ({N_OBS},) observations, got "
                f"{observation_space}"
            )
        if getattr(action_space, "shape", None) != (2,):
            raise ConfigError(
                f"scripted bot {self.name!r} needs the arena's (2,) wheel actions, got "
                f"{action_space}"
            )
        self.team = team
        self.turn_gain = turn_gain
        self.noise = noise
        self._rng, _ = seeding.np_random(seed)

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """Wheel commands ``(R, 2)`` float32 for observation rows ``(R, 24)``."""
        rows = np.asarray(obs, dtype=np.float64).reshape(-1, N_OBS)
        wheels = self.wheels(rows)
        if not deterministic and self.noise > 0:
            wheels = wheels + self._rng.normal(0.0, self.noise, size=wheels.shape)
        return np.clip(wheels, -1.0, 1.0).astype(np.float32)

    def wheels(self, obs: np.ndarray) -> np.ndarray:
        """Noise-free ``(R, 2)`` wheel commands; subclasses implement it."""
        raise NotImplementedError


class PursuitBot(ScriptedBot):
    """Chase the opponent the camera sees; with nobody in sight, wander off the walls."""

    name = "pursuit"

    def wheels(self, obs: np.ndarray) -> np.ndarray:
        bearing, seen = camera_bearing(obs[:, CAMERA])
        wander = _avoidance(obs) + np.array([1.0, 0.0])
        bearing = np.where(seen, bearing, np.arctan2(wander[:, 1], wander[:, 0]))
        return steer(bearing, self.turn_gain)


class EvasionBot(ScriptedBot):
    """Wait until the opponent is near, then run from it, away from walls (infrared) and back
    toward the centre (ground).

    Args:
        reaction: centre distance (mm) of the nearest opponent below which it runs; farther
            away it keeps still.
        speed: fraction of the top wheel speed at which it runs.
        *args, **kwargs: those of :class:`ScriptedBot`.
    """

    name = "evasion"

    #: Weight of the infrared push, and of the pull to the centre at full strength.
    WALL_WEIGHT = 2.5
    CENTRE_WEIGHT = 1.5

    def __init__(
        self, *args: Any, reaction: float = REACTION, speed: float = SPEED, **kwargs: Any
    ) -> None:
        super().__init__(*args, **kwargs)
        self.reaction = reaction
        self.speed = speed
        self._alarm = size_reading(reaction)

    def wheels(self, obs: np.ndarray) -> np.ndarray:
        bearing, seen = camera_bearing(obs[:, CAMERA])
        threat = seen * (0.5 + obs[:, SIZE])
        away = -threat[:, None] * np.stack([np.cos(bearing), np.sin(bearing)], axis=1)
        outward = obs[:, GROUND] @ _GROUND_XY
        norm = np.linalg.norm(outward, axis=1, keepdims=True)
        inward = -outward / np.maximum(norm, 1e-9)
        pull = self.CENTRE_WEIGHT * np.clip((obs[:, CENTRE] - 0.35) / 0.35, 0.0, 1.0)
        want = away + self.WALL_WEIGHT * _avoidance(obs) + pull[:, None] * inward
        still = np.linalg.norm(want, axis=1) < 1e-6
        want[still] = (1.0, 0.0)
        wheels = self.speed * steer(np.arctan2(want[:, 1], want[:, 0]), self.turn_gain)
        wheels[obs[:, SIZE] < self._alarm] = 0.0
        return wheels


def _avoidance(obs: np.ndarray) -> np.ndarray:
    """``(R, 2)`` push away from what the infrared rays feel, in the robot's frame."""
    return -(obs[:, IR] @ _RING_XY)


#: Factory of the ``"pursuit"`` scripted opponent (:data:`spwrap.plugins.envpack.ScriptedFactory`):
#: the class, called as ``pursuit(team, observation_space, action_space, seed, turn_gain, noise)``.
pursuit = PursuitBot
#: Factory of the ``"evasion"`` scripted opponent, called as :data:`pursuit` is, plus the
#: keywords ``reaction`` and ``speed``.
evasion = EvasionBot
