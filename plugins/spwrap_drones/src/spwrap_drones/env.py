"""3D predator-prey with Crazyflie quadcopters in PyBullet, as a PettingZoo ``ParallelEnv``.

Agents ``predator_0..`` then ``prey_0..`` each fly one Crazyflie 2.x (see
:mod:`spwrap_drones.crazyflie`) in a closed box arena: ``x`` in ``[-X/2, X/2]``, ``y`` in
``[-Y/2, Y/2]``, ``z`` in ``[0, Z]`` for ``box_size = (X, Y, Z)`` (the walls and ceiling are
bounds checks, the floor is a plane).

**Actions** (Box float32 in ``[-1, 1]``, the same for every agent):

- ``"vel"`` (default, shape 3): desired world-frame velocity ``a * max_speed`` (m/s), tracked
  by the cascaded PID of :mod:`spwrap_drones.control`.
- ``"rpm"`` (shape 4): the four rotor speeds ``hover_rpm * (1 + rpm_range * a)``, clipped to
  ``[0, max_rpm]`` (``rpm_range=0.05`` as gym-pybullet-drones; with ``rpm_range=1`` the
  action -1 stops the motors).

**Observations** (Box float32 in ``[-1, 1]``, shape ``12 * n_drones``): for every drone, own
drone first and then the others in agent order, the 12 values ``x, y, z, roll, pitch, yaw,
vx, vy, vz, wx, wy, wz`` normalised and clipped: ``x / (X/2)``, ``y / (Y/2)``,
``(z - Z/2) / (Z/2)``; angles ``/ pi``; world-frame velocities ``/ LIN_VEL_SCALE`` (2 m/s)
and world-frame angular velocities ``/ ANG_VEL_SCALE`` (2 pi rad/s).

**Episode end** (every agent ends together):

- catch: a predator's centre within ``catch_radius`` (0.13 m) of a prey's: the predators win
  (terminated);
- crash: a drone flips (``|roll|`` or ``|pitch|`` > pi/4), touches the floor (centre below
  ``FLOOR_Z`` = 0.02 m; the body's half height is 0.0125 m) or leaves the box (centre past a
  wall or the ceiling): its team loses (terminated); if drones of both teams crash on the
  same step the prey win, as at the time limit;
- time limit: after ``max_cycles`` control steps the prey win (truncated).

A catch outranks a crash on the same step. The final infos carry ``winner``
(``"predator"`` or ``"prey"``) and ``reason`` (``"catch"``, ``"crash"`` or ``"time"``) for
every agent.

**Rewards**: ``"thesis"`` (default): :func:`spwrap.env.rewards.thesis_rewards`, each step +1 for
the prey and -1 for the predators, at the end +10 for the winners and -10 for the losers (a
crash counts like a catch or a time-out: the crashing team -10, the other +10).
``"native"``: dense distance shaping, each step every predator gets ``-d / D`` (``d`` the
distance to its nearest prey, ``D`` the box diagonal) and every prey ``+d / D`` (to its
nearest predator); at the end +10 for the winners and -10 for the losers instead.

**Physics**: PyBullet in DIRECT mode, one physics client per env (``close()`` disconnects
it), gravity 9.8 m/s^2, ``physics_hz`` (240) steps per second, ``physics_hz // control_hz``
(5) substeps per env step with the motor command held; no drag or ground effect.
``render_mode="rgb_array"`` draws with PyBullet's CPU tiny renderer; ``env.trajectory``
gives every drone's positions of the episode so far, for 3D plots.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import pybullet as p
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from spwrap.env.batched.one_copy import ParallelReset, ParallelStep
from spwrap.env.rewards import TERMINAL, thesis_rewards
from spwrap.errors import ConfigError
from spwrap_drones.arena import Arena
from spwrap_drones.control import VelocityPID
from spwrap_drones.crazyflie import CF2X, MotorCommand, build_drone, step_physics

LIN_VEL_SCALE = 2.0
"""Linear velocity (m/s) that maps to 1 in the observation."""
ANG_VEL_SCALE = 2.0 * math.pi
"""Angular velocity (rad/s) that maps to 1 in the observation."""
FLOOR_Z = 0.02
"""A drone whose centre is below this height (m) has touched the floor."""
MAX_TILT = math.pi / 4
"""A drone whose ``|roll|`` or ``|pitch|`` exceeds this (rad) has flipped."""
ACTIONS = ("vel", "rpm")
REWARDS = ("thesis", "native")
#: One drone's state: position, roll-pitch-yaw, row-major rotation matrix (9 values),
#: linear velocity, angular velocity, all in the world frame.
DroneState = tuple[
    tuple[float, ...], tuple[float, ...], tuple[float, ...], tuple[float, ...], tuple[float, ...]
]
PREDATOR_COLOR = (0.85, 0.15, 0.1, 1.0)
PREY_COLOR = (0.1, 0.35, 0.9, 1.0)


class DronesParallelEnv(ParallelEnv):
    """Crazyflie predator-prey in a box (see the module docstring for the rules).

    Args:
        n_predators: number of predator drones.
        n_prey: number of prey drones.
        max_cycles: control steps until the prey win by time.
        box_size: arena extent ``(X, Y, Z)`` in m, centred on x = y = 0, floor at z = 0.
        physics_hz: physics steps per second.
        control_hz: control (env) steps per second; must divide ``physics_hz``.
        action: ``"vel"`` or ``"rpm"``.
        max_speed: speed (m/s) of a ``vel`` action of 1 on one axis.
        rpm_range: fraction of the hover rpm that an ``rpm`` action of 1 adds.
        reward: ``"thesis"`` or ``"native"``.
        randomize: uniform random starts instead of the fixed ones.
        min_separation: smallest distance (m) between two random starts.
        catch_radius: centre distance (m) below which a predator catches a prey.
        render_mode: ``None`` or ``"rgb_array"``.
        render_size: ``(width, height)`` of rendered frames in pixels.

    Example:
        >>> env = DronesParallelEnv()
        >>> obs, infos = env.reset(seed=0)
        >>> obs["predator_0"].shape
        (24,)
        >>> env.close()
    """

    metadata: dict[str, Any] = {
        "name": "drones_v0",
        "render_modes": ["rgb_array"],
        "render_fps": 48,
        "is_parallelizable": True,
    }
    #: ``trajectory`` rows are (x, y, z): trajectory plots are drawn in 3D
    trajectory_dims = 3

    def __init__(
        self,
        n_predators: int = 1,
        n_prey: int = 1,
        max_cycles: int = 1000,
        box_size: Sequence[float] = (3.0, 3.0, 2.0),
        physics_hz: int = 240,
        control_hz: int = 48,
        action: str = "vel",
        max_speed: float = 1.0,
        rpm_range: float = 0.05,
        reward: str = "thesis",
        randomize: bool = False,
        min_separation: float = 1.0,
        catch_radius: float = 0.13,
        render_mode: str | None = None,
        render_size: tuple[int, int] = (320, 240),
    ) -> None:
        _check(n_predators, n_prey, box_size, physics_hz, control_hz, action, reward, render_mode)
        self.n_predators = int(n_predators)
        self.n_prey = int(n_prey)
        self.max_cycles = int(max_cycles)
        self.box_size = tuple(float(s) for s in box_size)
        self.physics_hz = int(physics_hz)
        self.control_hz = int(control_hz)
        self.substeps = self.physics_hz // self.control_hz
        self.action_type = action
        self.max_speed = float(max_speed)
        self.rpm_range = float(rpm_range)
        self.reward_type = reward
        self.randomize = bool(randomize)
        self.min_separation = float(min_separation)
        self.catch_radius = float(catch_radius)
        self.render_mode = render_mode
        self.render_size = (int(render_size[0]), int(render_size[1]))
        self.metadata = {**self.metadata, "render_fps": self.control_hz}
        self.model = CF2X

        self.predators = [f"predator_{i}" for i in range(self.n_predators)]
        self.prey = [f"prey_{i}" for i in range(self.n_prey)]
        self.possible_agents = self.predators + self.prey
        self.agents: list[str] = []
        n = len(self.possible_agents)
        self._n = n
        obs_dim = 12 * n
        act_dim = 3 if action == "vel" else 4
        self.observation_spaces = {
            a: gym.spaces.Box(-1.0, 1.0, (obs_dim,), np.float32) for a in self.possible_agents
        }
        self.action_spaces = {
            a: gym.spaces.Box(-1.0, 1.0, (act_dim,), np.float32) for a in self.possible_agents
        }
        self._act_dim = act_dim

        self.arena = Arena(self.box_size)
        hx, hy, hz = self.arena.half
        # Normalisation of one drone's 12 values: x, y and z scales, the z offset, then the
        # angle, linear velocity and angular velocity scales.
        self._norm = (1 / hx, 1 / hy, 1 / hz, hz, 1 / math.pi, 1 / LIN_VEL_SCALE, 1 / ANG_VEL_SCALE)
        # Walls (|x| and |y| bounds) and ceiling of the crash rule.
        self._bounds = (hx, hy, self.box_size[2])
        # Row i of the observation matrix: drone i's values, then the others in agent order.
        order = [[i] + [j for j in range(n) if j != i] for i in range(n)]
        self._perm = np.array(
            [[12 * j + k for j in row for k in range(12)] for row in order], dtype=np.intp
        )
        # Step reward while the episode goes on, when it does not depend on the state.
        self._survival = (
            thesis_rewards(self.predators, self.prey, caught=False, time_up=False)
            if reward == "thesis"
            else None
        )
        self._catch_r2 = self.catch_radius**2
        self._pairs = [
            (i, self.n_predators + j) for i in range(self.n_predators) for j in range(self.n_prey)
        ]

        self._client = p.connect(p.DIRECT)
        c = self._client
        p.setGravity(0.0, 0.0, -self.model.gravity, physicsClientId=c)
        p.setTimeStep(1.0 / self.physics_hz, physicsClientId=c)
        visual = render_mode is not None
        self._floor = self.arena.build(c, visual)
        starts = self.arena.fixed_starts(self.n_predators, self.n_prey)
        self._bodies = [
            build_drone(
                c,
                self.model,
                starts[i],
                (PREDATOR_COLOR if i < self.n_predators else PREY_COLOR) if visual else None,
            )
            for i in range(n)
        ]
        self._pid = VelocityPID(n, 1.0 / self.control_hz, self.model)
        self._motor_positions = self.model.motor_positions
        self._hover_rpm = self.model.hover_rpm
        self._max_rpm = self.model.max_rpm
        self._camera = self.arena.camera(c, *self.render_size) if visual else None
        self._np_random: np.random.Generator | None = None
        self._t = 0
        self._states: list[DroneState] = []
        self._crashed: list[bool] = []
        self._path: list[list[DroneState]] = []

    # ------------------------------------------------------------------ spaces

    def observation_space(self, agent: str) -> gym.spaces.Box:
        """The observation space of ``agent`` (the same object at every call)."""
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gym.spaces.Box:
        """The action space of ``agent`` (the same object at every call)."""
        return self.action_spaces[agent]

    # ------------------------------------------------------------------ episode

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> ParallelReset:
        """Put every drone at its start, level and at rest.

        Args:
            seed: seeds ``np_random`` (used by ``randomize``); ``None`` keeps the stream.
            options: unused.
        """
        if seed is not None or self._np_random is None:
            self._np_random, _ = seeding.np_random(seed)
        if self.randomize:
            starts = self.arena.random_starts(self._np_random, self._n, self.min_separation)
        else:
            starts = self.arena.fixed_starts(self.n_predators, self.n_prey)
        c = self._client
        level = (0.0, 0.0, 0.0, 1.0)
        for body, start in zip(self._bodies, starts):
            p.resetBasePositionAndOrientation(body, start, level, physicsClientId=c)
            p.resetBaseVelocity(body, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), physicsClientId=c)
        self._pid.reset()
        self.agents = list(self.possible_agents)
        self._t = 0
        self._path = []
        obs = self._read_state()
        return dict(zip(self.agents, obs)), {a: {} for a in self.agents}

    def step(self, actions: dict[str, np.ndarray]) -> ParallelStep:
        """Apply one action per agent for one control step (``substeps`` physics steps).

        A live agent missing from ``actions`` gets the zero action (hover in ``vel`` mode).
        """
        agents = self.agents
        if not agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        commands = self._commands(actions)
        step_physics(self._client, self._bodies, commands, self._motor_positions, self.substeps)
        self._t += 1
        observations = dict(zip(agents, self._read_state()))
        winner, reason = self._outcome()
        if winner is None:
            survival = self._survival
            rewards = survival.copy() if survival else self._step_rewards(None)
            done = dict.fromkeys(agents, False)
            return observations, rewards, done, done.copy(), {a: {} for a in agents}
        rewards = self._step_rewards(winner)
        ended = reason != "time"
        terminated = dict.fromkeys(agents, ended)
        truncated = dict.fromkeys(agents, not ended)
        infos = {a: {"winner": winner, "reason": reason} for a in agents}
        self.agents = []
        return observations, rewards, terminated, truncated, infos

    @property
    def trajectory(self) -> dict[str, np.ndarray]:
        """Centre positions (m) of every drone so far this episode: agent -> array (T, 3),
        the start included."""
        path = np.array([[state[0] for state in step] for step in self._path], dtype=np.float64)
        path = path.reshape(len(self._path), self._n, 3)
        return {a: path[:, i].copy() for i, a in enumerate(self.possible_agents)}

    def render(self) -> np.ndarray | None:
        """An RGB frame (uint8, height x width x 3) from PyBullet's CPU tiny renderer."""
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; nothing is drawn")
            return None
        width, height = self.render_size
        assert self._camera is not None, "a render_mode builds the camera in __init__"
        view, proj = self._camera
        _, _, rgba, _, _ = p.getCameraImage(
            width,
            height,
            viewMatrix=view,
            projectionMatrix=proj,
            renderer=p.ER_TINY_RENDERER,
            physicsClientId=self._client,
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[:, :, :3].copy()

    def close(self) -> None:
        """Disconnect the physics client (safe to call twice)."""
        if self._client >= 0:
            p.disconnect(physicsClientId=self._client)
            self._client = -1

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    # ------------------------------------------------------------------ hot path

    def _commands(self, actions: dict[str, np.ndarray]) -> list[MotorCommand]:
        """Motor commands of every drone from its clipped action (zeros when missing)."""
        get = actions.get
        if self.action_type == "rpm":
            command = self.model.command_from_rpm
            hover = self._hover_rpm
            top = self._max_rpm
            k = self.rpm_range
            out = []
            for agent in self.possible_agents:
                rpms = [hover * (1.0 + k * a) for a in _action_row(get(agent), 4)]
                out.append(command([0.0 if r < 0.0 else (top if r > top else r) for r in rpms]))
            return out
        v = self.max_speed
        thrusts = self._pid.thrusts
        from_thrusts = self.model.command_from_thrusts
        out = []
        for i, agent in enumerate(self.possible_agents):
            _, rpy, rot, vel, rates = self._states[i]
            ax, ay, az = _action_row(get(agent), 3)
            out.append(from_thrusts(thrusts(i, rpy, rot, vel, rates, v * ax, v * ay, v * az)))
        return out

    def _read_state(self) -> np.ndarray:
        """Read every drone's state once; return the observation matrix (one row per agent).

        The state of drone ``i`` is kept as ``self._states[i] = (position, roll-pitch-yaw,
        rotation matrix, linear velocity, angular velocity)`` for the controller and rules,
        and ``self._crashed[i]`` tells whether it flipped, touched the floor or left the box.

        The observation is normalised and clipped in Python floats and converted to float32
        once: NumPy ufuncs on such short vectors cost more than they compute (and their
        AVX-512 kernels slow the physics step that follows).
        """
        c = self._client
        pose = p.getBasePositionAndOrientation
        velocity = p.getBaseVelocity
        euler = p.getEulerFromQuaternion
        matrix = p.getMatrixFromQuaternion
        kx, ky, kz, hz, ka, kv, kw = self._norm
        hx, hy, top = self._bounds
        states = []
        crashed = []
        flat: list[float] = []
        for body in self._bodies:
            xyz, quat = pose(body, c)
            lin, ang = velocity(body, c)
            rpy = euler(quat)
            states.append((xyz, rpy, matrix(quat), lin, ang))
            x, y, z = xyz
            roll, pitch, yaw = rpy
            vx, vy, vz = lin
            wx, wy, wz = ang
            crashed.append(
                abs(roll) > MAX_TILT
                or abs(pitch) > MAX_TILT
                or z < FLOOR_Z
                or z > top
                or abs(x) > hx
                or abs(y) > hy
            )
            flat += (
                x * kx,
                y * ky,
                (z - hz) * kz,
                roll * ka,
                pitch * ka,
                yaw * ka,
                vx * kv,
                vy * kv,
                vz * kv,
                wx * kw,
                wy * kw,
                wz * kw,
            )
        self._states = states
        self._crashed = crashed
        self._path.append(states)
        clipped = [-1.0 if v < -1.0 else (1.0 if v > 1.0 else v) for v in flat]
        return np.array(clipped, np.float32)[self._perm]

    def _outcome(self) -> tuple[str | None, str | None]:
        """``(winner, reason)`` of this step, ``(None, None)`` while the episode goes on."""
        states = self._states
        r2 = self._catch_r2
        for i, j in self._pairs:
            ax, ay, az = states[i][0]
            bx, by, bz = states[j][0]
            dx, dy, dz = ax - bx, ay - by, az - bz
            if dx * dx + dy * dy + dz * dz < r2:
                return "predator", "catch"
        crashed = self._crashed
        if True in crashed:
            if True in crashed[: self.n_predators]:
                return "prey", "crash"
            return "predator", "crash"
        if self._t >= self.max_cycles:
            return "prey", "time"
        return None, None

    def _step_rewards(self, winner: str | None) -> dict[str, float]:
        """Rewards of this step given its winner (``None`` while the episode goes on)."""
        if self.reward_type == "thesis":
            return thesis_rewards(
                self.predators,
                self.prey,
                caught=winner == "predator",
                time_up=winner == "prey",
            )
        if winner is not None:
            sign = 1.0 if winner == "predator" else -1.0
            rewards = dict.fromkeys(self.predators, sign * TERMINAL)
            rewards.update(dict.fromkeys(self.prey, -sign * TERMINAL))
            return rewards
        pos = [state[0] for state in self._states]
        k = self.n_predators
        rewards = {}
        for i, agent in enumerate(self.predators):
            rewards[agent] = -min(math.dist(pos[i], pos[k + j]) for j in range(self.n_prey))
        for j, agent in enumerate(self.prey):
            rewards[agent] = min(math.dist(pos[k + j], pos[i]) for i in range(k))
        return {a: r / self.arena.diagonal for a, r in rewards.items()}


def _action_row(action: Any, dim: int) -> list[float]:
    """One agent's action as ``dim`` floats clipped to ``[-1, 1]`` (zeros for ``None``)."""
    if action is None:
        return [0.0] * dim
    values = action.tolist() if isinstance(action, np.ndarray) else list(action)
    if len(values) != dim:
        raise ValueError(f"a drone action has {dim} values, got {len(values)}: {action!r}")
    return [-1.0 if v < -1.0 else (1.0 if v > 1.0 else float(v)) for v in values]


def _check(
    n_predators: int,
    n_prey: int,
    box_size: Sequence[float],
    physics_hz: int,
    control_hz: int,
    action: str,
    reward: str,
    render_mode: str | None,
) -> None:
    """Raise :class:`~spwrap.errors.ConfigError` for arguments the env cannot run with."""
    if n_predators < 1 or n_prey < 1:
        raise ConfigError(f"need at least one predator and one prey, got {n_predators}, {n_prey}")
    if len(box_size) != 3 or min(box_size) <= 0:
        raise ConfigError(f"box_size must be three positive lengths in m, got {box_size!r}")
    if control_hz <= 0 or physics_hz <= 0 or physics_hz % control_hz:
        raise ConfigError(
            f"control_hz={control_hz} must be positive and divide physics_hz={physics_hz}"
        )
    if action not in ACTIONS:
        raise ConfigError(f"action={action!r}; accepted: {', '.join(ACTIONS)}")
    if reward not in REWARDS:
        raise ConfigError(f"reward={reward!r}; accepted: {', '.join(REWARDS)}")
    if render_mode not in (None, "rgb_array"):
        raise ConfigError(f"render_mode={render_mode!r}; accepted: None, 'rgb_array'")
