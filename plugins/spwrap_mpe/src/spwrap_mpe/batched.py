"""BatchedTag: ``B`` copies of the pack's simple_tag stepped together with numpy array operations.

The pack's env (:class:`~spwrap_mpe.tag.TagEpisode` over mpe2's simple_tag) steps one world
with a Python loop over entities and pairs, about 7k steps a second. This core holds every
copy's state in ``(B, N, 2)`` arrays and does mpe2's arithmetic on them in mpe2's order, so a
copy gives the same observations, rewards, terminations and winners as the env, bit for bit
(``plugins/spwrap_mpe/tests/test_mpe_batched.py`` plays both side by side):

- reset (``mpe2 simple_tag.Scenario.reset_world``): each agent's position uniform in
  ``[-1, 1]^2``, then each landmark's in ``[-0.9, 0.9]^2``, drawn in that order from the
  copy's own generator (``seeding.np_random(seed + i)``, as ``env.reset(seed=seed + i)``);
  velocities zero;
- actions (``SimpleEnv._set_action``): continuous ``u = (a[2] - a[1], a[4] - a[3])`` after
  clipping to ``[0, 1]`` (PettingZoo's ``ClipOutOfBoundsWrapper``), discrete ``1..4`` the unit
  moves; times the agent's ``accel`` (3 predators, 4 prey);
- forces (``World.apply_environment_force``): every pair of colliding entities pushes apart
  with ``contact_force * delta / dist * logaddexp(0, -(dist - dist_min) / k) * k``
  (``contact_force`` 100, ``k = contact_margin`` 1e-3); landmarks (size 0.2) do not move;
  each agent's force sums its action and the pair forces in mpe2's pair order;
- integration (``World.integrate_state``): ``pos += vel * dt``, ``vel *= 1 - damping``,
  ``vel += force / mass * dt`` (``dt`` 0.1, damping 0.25, mass 1), then the speed capped at
  ``max_speed`` (1.0 predators, 1.3 prey);
- the episode rules of :class:`~spwrap_mpe.tag.TagEpisode`: a catch (centres closer than the
  two sizes, 0.075 and 0.05) ends the copy with the predators' win (with ``end_on_catch``),
  ``max_cycles`` with the prey's; the thesis reward or simple_tag's native one.

Observations are simple_tag's: ``[vel, pos, landmarks - pos, others - pos, prey velocities]``
as float32. A predator sees every prey's velocity, a prey every other prey's, so a prey's
row is two numbers shorter: the core's rows are the predators' width, a prey's own numbers
first and zeros after them (what SuperSuit's ``pad_observations_v0`` gives), and
``observation_spaces`` holds each agent's own space (the optional attribute of the batched-env
protocol, :class:`spwrap.plugins.envpack.BatchedEnv`).

Finished copies stay frozen (same state, zero rewards, the same done flags) until the caller
resets them with :meth:`BatchedTag.reset_copies`.

Example:
    >>> core = BatchedTag(4, MpeTagParams())
    >>> core.reset(seed=0).shape
    (4, 2, 8)
    >>> out = core.step(np.zeros((4, 2, 5), dtype=np.float32))
    >>> out.rewards.shape, out.winner.tolist()
    ((4, 2), [0, 0, 0, 0])
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from spwrap.env.batched.core import RUNNING as RUNNING
from spwrap.env.batched.core import BatchedCore, StepResult
from spwrap.env.rewards import SURVIVAL, TERMINAL
from spwrap.errors import SpwrapError
from spwrap.plugins.predator_prey import PREDATOR_PREY_WINNERS, PREDATOR_WON, PREY_WON
from spwrap_mpe.tag import MpeTagParams

#: ``winner`` codes of :class:`~spwrap.env.batched.core.StepResult` (:data:`RUNNING`,
#: :data:`PREDATOR_WON`, :data:`PREY_WON`), and the team name each stands for.
WINNER_NAMES = PREDATOR_PREY_WINNERS

#: mpe2's world constants (``mpe2._mpe_utils.core.World``) and simple_tag's agents.
DT, DAMPING, CONTACT_FORCE, CONTACT_MARGIN = 0.1, 0.25, 1e2, 1e-3
PREDATOR_SIZE, PREY_SIZE, LANDMARK_SIZE = 0.075, 0.05, 0.2
PREDATOR_ACCEL, PREY_ACCEL = 3.0, 4.0
PREDATOR_MAX_SPEED, PREY_MAX_SPEED = 1.0, 1.3
#: an action's physical dimension in mpe2 (no-op, left, right, down, up)
N_MOVES = 5


class TagCoreError(SpwrapError):
    """Bad input to the batched core: a wrong action shape, a discrete action out of range."""


def agent_names(n_predators: int, n_prey: int) -> list[str]:
    """Agent ids in simple_tag's order: ``adversary_0.., agent_0..``."""
    return [f"adversary_{i}" for i in range(n_predators)] + [f"agent_{i}" for i in range(n_prey)]


def observation_width(n_predators: int, n_prey: int, n_landmarks: int, predator: bool) -> int:
    """The length of one agent's simple_tag observation."""
    n = n_predators + n_prey
    return 4 + 2 * n_landmarks + 2 * (n - 1) + 2 * (n_prey if predator else n_prey - 1)


def _bound(x: np.ndarray) -> np.ndarray:
    """simple_tag's penalty for a prey at ``|coordinate| = x`` (``agent_reward.bound``)."""
    with np.errstate(over="ignore"):
        far = np.minimum(np.exp(2 * x - 2), 10)
    return np.where(x < 0.9, 0.0, np.where(x < 1.0, (x - 0.9) * 10, far))


class BatchedTag(BatchedCore):
    """``n_copies`` independent simple_tag worlds with the pack's episode rules.

    The copies' generators, resets and done flags are :class:`~spwrap.env.batched.core.BatchedCore`'s.

    Args:
        n_copies: number of copies ``B``.
        params: the pack's parameters (:class:`~spwrap_mpe.tag.MpeTagParams`).

    Attributes:
        agents: agent ids of one copy, ``adversary_0.., agent_0..`` (``N`` of them).
        pos, vel: ``(B, N, 2)`` agent positions and velocities. ``landmarks``: ``(B, L, 2)``.
        steps: ``(B,)`` steps of each copy's episode. ``done``: ``(B,)`` the copy finished
            and waits for :meth:`reset_copies`. ``winner``: ``(B,)`` int8 winner codes.
        caught: ``(B,)`` bool, the copy ended by a catch (the core's ``terminal``).
        observation_space: the predators' (the widest) observation space; every row has it.
        observation_spaces: agent -> that agent's own space (a prey's is two shorter).
        action_space: ``Box(0, 1, (5,))``, or ``Discrete(5)`` with discrete actions.
    """

    #: team name of each ``winner`` code (the batched-env protocol of spwrap.plugins.envpack)
    winner_names = WINNER_NAMES
    error = TagCoreError

    def __init__(self, n_copies: int, params: MpeTagParams | None = None) -> None:
        super().__init__(n_copies)
        p = params if params is not None else MpeTagParams()
        self.params = p
        B = n_copies
        self.n_predators, self.n_prey, self.n_landmarks = p.n_predators, p.n_prey, p.num_obstacles
        self.agents = agent_names(p.n_predators, p.n_prey)
        N, L = self.n_agents, self.n_landmarks = len(self.agents), p.num_obstacles
        self.is_predator = np.arange(N) < p.n_predators
        pred = self.is_predator
        self.size = np.where(pred, PREDATOR_SIZE, PREY_SIZE)
        self.accel = np.where(pred, PREDATOR_ACCEL, PREY_ACCEL)
        self.max_speed = np.where(pred, PREDATOR_MAX_SPEED, PREY_MAX_SPEED)
        # every entity's size (agents, then landmarks) and the contact distance of each pair
        sizes = np.concatenate([self.size, np.full(L, LANDMARK_SIZE)])
        self._dist_min = self.size[:, None] + sizes[None, :]  # (N, E)
        self._catch_min = self.size[:, None] + self.size[None, :]  # (N, N)
        self.max_cycles, self.continuous = p.max_cycles, p.continuous_actions
        self.end_on_catch, self.reward_scheme = p.end_on_catch, p.reward
        # observation indices: the others of each agent in world order, the prey it sees
        # the velocity of (a prey's last slot points at itself and is zeroed)
        self._others = np.array([[j for j in range(N) if j != i] for i in range(N)])
        prey = np.flatnonzero(~pred)
        self._seen = np.array(
            [[j for j in prey if j != i] + ([i] if not pred[i] else []) for i in range(N)]
        )
        self._seen_pad = ~pred  # whose last velocity slot is padding
        self.obs_width = observation_width(p.n_predators, p.n_prey, L, predator=True)
        box = spaces.Box(-np.float32(np.inf), np.float32(np.inf), (self.obs_width,), np.float32)
        self.observation_space: gym.Space = box
        self.observation_spaces: dict[str, gym.Space] = {
            a: spaces.Box(
                -np.float32(np.inf),
                np.float32(np.inf),
                (observation_width(p.n_predators, p.n_prey, L, bool(pred[i])),),
                np.float32,
            )
            for i, a in enumerate(self.agents)
        }
        self.action_space: gym.Space = (
            spaces.Box(low=0, high=1, shape=(N_MOVES,)) if self.continuous else spaces.Discrete(5)
        )
        self.pos = np.zeros((B, N, 2))
        self.vel = np.zeros((B, N, 2))
        self.landmarks = np.zeros((B, L, 2))
        self.obs = self._observe(self.pos, self.vel, self.landmarks)

    # ----------------------------------------------------------------- reset
    @property
    def caught(self) -> np.ndarray:
        """``(B,)`` bool, the copy ended by a catch (the ``terminal`` flag of the core)."""
        return self.terminal

    def _restart(self, idx: np.ndarray) -> None:
        """``reset_world``'s draws from each copy's generator; velocities zero."""
        for i in idx:
            rng = self.rng(int(i))
            for a in range(self.n_agents):  # reset_world's order of draws
                self.pos[i, a] = rng.uniform(-1, +1, 2)
            for m in range(self.n_landmarks):
                self.landmarks[i, m] = rng.uniform(-0.9, +0.9, 2)
        self.vel[idx] = 0.0

    def _observe_copies(self, idx: np.ndarray) -> np.ndarray:
        return self._observe(self.pos[idx], self.vel[idx], self.landmarks[idx])

    # ------------------------------------------------------------------ step
    def step(self, actions: np.ndarray) -> StepResult:
        """Advance every copy that has not finished by one step.

        Args:
            actions: ``(B, N, 5)`` in ``[0, 1]`` (clipped), or ``(B, N)`` moves ``0..4``.

        Returns:
            A :class:`StepResult`.
        """
        u = self._action_force(np.asarray(actions))
        live = ~self.done
        pos, vel = self._integrate(self.pos, self.vel, u)
        all_live = bool(live.all())
        if not all_live:
            pos = np.where(live[:, None, None], pos, self.pos)
            vel = np.where(live[:, None, None], vel, self.vel)
        self.pos, self.vel = pos, vel
        steps = self.steps + live
        self.steps = steps
        caught = self._caught(pos) & live
        won = caught if self.end_on_catch else np.zeros_like(caught)
        time_up = (steps >= self.max_cycles) & live & ~won
        rewards = self._rewards(pos, won, time_up, caught)
        if not all_live:
            rewards = rewards * live[:, None]
        self._end_copies(won, time_up)
        self.winner[won] = PREDATOR_WON
        self.winner[time_up] = PREY_WON
        self.obs = self._observe(pos, vel, self.landmarks)
        return self._result(rewards)

    def _action_force(self, actions: np.ndarray) -> np.ndarray:
        """``(B, N, 2)`` action forces, as ``_set_action`` makes ``agent.action.u``."""
        B, N = self.n_copies, self.n_agents
        if self.continuous:
            if actions.shape != (B, N, N_MOVES):
                raise TagCoreError(
                    f"actions must have shape ({B}, {N}, {N_MOVES}), got {actions.shape}"
                )
            if actions.dtype.kind != "f":
                actions = actions.astype(np.float64)
            if np.isnan(actions).any():
                raise TagCoreError("actions hold NaN")
            # the clip in the actions' own dtype, as PettingZoo's ClipOutOfBoundsWrapper
            a = np.clip(actions, np.float32(0), np.float32(1))
            u = np.zeros((B, N, 2))
            u[..., 0] += a[..., 2] - a[..., 1]
            u[..., 1] += a[..., 4] - a[..., 3]
        else:
            if actions.shape not in ((B, N), (B, N, 1)):
                raise TagCoreError(f"actions must have shape ({B}, {N}), got {actions.shape}")
            a = actions.reshape(B, N)
            if a.dtype.kind == "f" and not (a == np.round(a)).all():
                raise TagCoreError("discrete actions must be whole numbers 0..4")
            a = a.astype(np.int64)
            if ((a < 0) | (a > 4)).any():
                raise TagCoreError(f"discrete actions must be in 0..4, got {a[(a < 0) | (a > 4)]}")
            u = np.zeros((B, N, 2))
            u[..., 0] = np.where(a == 1, -1.0, np.where(a == 2, 1.0, 0.0))
            u[..., 1] = np.where(a == 3, -1.0, np.where(a == 4, 1.0, 0.0))
        u *= self.accel[None, :, None]
        return u + 0.0  # ``agent.action.u + noise`` with no motor noise

    def _integrate(
        self, pos: np.ndarray, vel: np.ndarray, u: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """One ``World.step``: the pair forces, then ``integrate_state``."""
        N = self.n_agents
        ents = np.concatenate([pos, self.landmarks], axis=1) if self.n_landmarks else pos
        delta = pos[:, :, None, :] - ents[:, None, :, :]  # (B, N, E, 2): agent minus entity
        dist = np.sqrt(np.square(delta[..., 0]) + np.square(delta[..., 1]))
        k = CONTACT_MARGIN
        with np.errstate(divide="ignore", invalid="ignore"):
            penetration = np.logaddexp(0, -(dist - self._dist_min) / k) * k
            push = CONTACT_FORCE * delta / dist[..., None] * penetration[..., None]
        # an agent's force: its action, then each other entity's push in mpe2's pair order
        # (pairs (a, i) with a < i, then (i, b) with b > i: the other entity's index ascending)
        force = u
        for j in range(ents.shape[1]):
            if j < N:
                contrib = push[:, :, j].copy()
                contrib[:, j] = 0.0  # no push from itself
                force = force + contrib
            else:
                force = force + push[:, :, j]
        pos = pos + vel * DT
        vel = vel * (1 - DAMPING)
        vel = vel + (force / 1.0) * DT
        speed = np.sqrt(np.square(vel[..., 0]) + np.square(vel[..., 1]))
        fast = speed > self.max_speed
        if fast.any():
            with np.errstate(divide="ignore", invalid="ignore"):
                capped = vel / speed[..., None] * self.max_speed[None, :, None]
            vel = np.where(fast[..., None], capped, vel)
        return pos, vel

    def _touching(self, pos: np.ndarray) -> np.ndarray:
        """``(B, N_pred, N_prey)``: predator ``p`` touches prey ``q`` (``is_collision``)."""
        P = self.n_predators
        d = pos[:, :P, None, :] - pos[:, None, P:, :]
        dist = np.sqrt(np.square(d[..., 0]) + np.square(d[..., 1]))
        return dist < self._catch_min[:P, P:]

    def _caught(self, pos: np.ndarray) -> np.ndarray:
        return np.asarray(self._touching(pos).any(axis=(1, 2)))

    def _rewards(
        self, pos: np.ndarray, won: np.ndarray, time_up: np.ndarray, caught: np.ndarray
    ) -> np.ndarray:
        """``(B, N)`` rewards of one step under ``params.reward``."""
        if self.reward_scheme == "thesis":
            prey = np.where(won, -TERMINAL, np.where(time_up, TERMINAL, SURVIVAL))
            return np.where(self.is_predator, -prey[:, None], prey[:, None])
        touching = self._touching(pos)  # simple_tag's own reward (adversary_/agent_reward)
        pred = 10.0 * touching.sum(axis=(1, 2))
        prey = 0.0 - 10.0 * touching.sum(axis=1)  # (B, N_prey)
        ab = np.abs(pos[:, self.n_predators :])
        prey = prey - _bound(ab[..., 0]) - _bound(ab[..., 1])
        return np.concatenate(
            [np.repeat(pred[:, None], self.n_predators, axis=1), prey], axis=1
        ).astype(np.float64)

    def _observe(self, pos: np.ndarray, vel: np.ndarray, landmarks: np.ndarray) -> np.ndarray:
        """``(B, N, D)`` float32 observations, a prey's row padded with two zeros."""
        B, N = pos.shape[:2]
        parts = [vel, pos]
        if self.n_landmarks:
            parts.append((landmarks[:, None, :, :] - pos[:, :, None, :]).reshape(B, N, -1))
        if N > 1:
            parts.append((pos[:, self._others] - pos[:, :, None, :]).reshape(B, N, -1))
        seen = vel[:, self._seen].copy()  # (B, N, n_prey, 2)
        seen[:, self._seen_pad, -1] = 0.0
        parts.append(seen.reshape(B, N, -1))
        return np.concatenate(parts, axis=2).astype(np.float32)
