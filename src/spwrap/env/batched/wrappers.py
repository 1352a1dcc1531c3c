"""Batched equivalents of the config's env wrappers, for a pack's batched core.

A pack's :class:`~spwrap.plugins.envpack.BatchedEnv` steps B copies with array operations; the
SuperSuit wrappers of ``env.wrappers`` (:mod:`spwrap.env.wrappers`) wrap one ParallelEnv each.
This module has numpy versions of the cheap ones that give exactly what SuperSuit gives each
copy (tests/test_batched_wrappers.py compares them on the arena's batched core against
per-copy SuperSuit, step by step, with staggered resets). Each is a :class:`BatchedWrapper`:
it takes the batched env it wraps and is a batched env itself, so a list applies in order like
the SuperSuit list. Observation history (frame stacks, delays, maxima) is kept per copy and
agent, and starts again for the copies that :meth:`BatchedWrapper.reset_copies` resets.
A wrapper raises :class:`Unsupported` for arguments or spaces it has no batched form for.
The table of the names that have one, the check of a spec list against a core's spaces and
the wrapping of a core in it are in :mod:`spwrap.env.batched.apply`.

One difference is deliberate and invisible to training: an agent that has finished while its
copy goes on keeps receiving frames here (SuperSuit stops updating it), and self-play masks
that agent's observations until the copy resets.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from spwrap.errors import ConfigError
from spwrap.plugins.envpack import BatchedEnv


class Unsupported(Exception):
    """A wrapper has no batched equivalent for these arguments or spaces (the reason)."""


class BatchedWrapper:
    """Base class: a batched env wrapping another; subclasses override the four hooks.

    Args:
        env: the batched env to wrap.

    The hooks see whole ``(B, N, ...)`` arrays: :meth:`observe_reset` the observations after
    a reset of the copies in ``mask``, :meth:`observe_step` those after a step,
    :meth:`action` the actions before the step, :meth:`reward` the rewards after it.
    """

    def __init__(self, env: BatchedEnv) -> None:
        self.env = env
        self.agents = list(env.agents)
        self.n_copies = env.n_copies
        self.winner_names = env.winner_names
        self.observation_space: gym.Space = env.observation_space
        self.action_space: gym.Space = env.action_space

    # --- the BatchedEnv protocol -----------------------------------------------------------
    def reset(self, seed: int | None = None) -> np.ndarray:
        """Reset every copy (copy ``i`` seeded ``seed + i``); ``(B, N, *obs)``."""
        obs = np.asarray(self.env.reset(seed=seed))
        return self.observe_reset(obs, np.ones(self.n_copies, dtype=bool))

    def reset_copies(self, mask: np.ndarray, seed: int | None = None) -> np.ndarray:
        """Reset the copies where ``mask`` is true; all observations ``(B, N, *obs)``."""
        mask = np.asarray(mask, dtype=bool)
        return self.observe_reset(np.asarray(self.env.reset_copies(mask, seed=seed)), mask)

    def step(self, actions: np.ndarray) -> Any:
        """``(obs, rewards, terminated, truncated, winner codes)``, as the wrapped env's."""
        out = self.env.step(self.action(np.asarray(actions)))
        if not isinstance(out, (tuple, list)) or len(out) != 5:
            return out  # the self-play env reports a malformed step with its own message
        obs, rewards, terminated, truncated, winner = out
        obs = self.observe_step(np.asarray(obs))
        return obs, self.reward(np.asarray(rewards)), terminated, truncated, winner

    def close(self) -> None:
        """Close the wrapped env, if it can be closed."""
        close = getattr(self.env, "close", None)
        if callable(close):
            close()

    # --- hooks -----------------------------------------------------------------------------
    def observe_reset(self, obs: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """Observations after the copies in ``mask`` were reset (the others unchanged)."""
        return self.observe_step(obs)

    def observe_step(self, obs: np.ndarray) -> np.ndarray:
        """Observations after a step of every copy."""
        return obs

    def action(self, actions: np.ndarray) -> np.ndarray:
        """Actions as the wrapped env should get them."""
        return actions

    def reward(self, rewards: np.ndarray) -> np.ndarray:
        """Rewards as the caller should get them."""
        return rewards


def _box(space: gym.Space, what: str, name: str) -> gym.spaces.Box:
    if not isinstance(space, gym.spaces.Box):
        raise Unsupported(f"{name} needs Box {what}s here, got {space}")
    return space


class FrameStack(BatchedWrapper):
    """``frame_stack_v1`` / ``frame_stack_v2`` for 1-D Box observations.

    The observation is the last ``stack_size`` frames concatenated, oldest first (for 1-D
    frames SuperSuit's ``stack_dim`` 0 and -1 give this same layout). At a reset the older
    slots are zeros (v1) or the first frame repeated (v2, ``repeat_first=True``).
    """

    def __init__(
        self, env: BatchedEnv, stack_size: int = 4, stack_dim: int = -1, repeat_first: bool = False
    ) -> None:
        super().__init__(env)
        name = "frame_stack_v2" if repeat_first else "frame_stack_v1"
        space = _box(env.observation_space, "observation", name)
        if len(space.shape) != 1:
            raise Unsupported(f"{name} is batched for 1-D observations only, not {space.shape}")
        self.k, self.d, self.repeat_first = int(stack_size), space.shape[0], repeat_first
        self.observation_space = gym.spaces.Box(
            np.tile(space.low, self.k), np.tile(space.high, self.k), dtype=space.dtype
        )
        self.stack = np.zeros((self.n_copies, len(self.agents), self.k * self.d), space.dtype)

    def observe_reset(self, obs: np.ndarray, mask: np.ndarray) -> np.ndarray:
        stack = self.stack.copy()
        if self.repeat_first:
            stack[mask] = np.tile(obs[mask], self.k)
        else:
            stack[mask] = 0
            stack[mask, :, -self.d :] = obs[mask]
        self.stack = stack
        return stack

    def observe_step(self, obs: np.ndarray) -> np.ndarray:
        stack = np.empty_like(self.stack)  # new arrays: earlier results are never changed
        stack[..., : -self.d] = self.stack[..., self.d :]
        stack[..., -self.d :] = obs
        self.stack = stack
        return stack


class _History(BatchedWrapper):
    """The last ``size`` frames of every copy and agent, ``(B, N, size, *obs)``, with the
    number of frames since each copy's reset."""

    def __init__(self, env: BatchedEnv, size: int) -> None:
        super().__init__(env)
        space = env.observation_space
        self.size = int(size)
        self.frames = np.zeros(
            (self.n_copies, len(self.agents), self.size, *(space.shape or ())), space.dtype
        )
        self.seen = np.zeros(self.n_copies, dtype=np.int64)

    def _push(self, obs: np.ndarray, mask: np.ndarray | None = None) -> None:
        frames = np.concatenate([self.frames[:, :, 1:], obs[:, :, None]], axis=2)
        if mask is None:
            self.frames, self.seen = frames, self.seen + 1
        else:
            self.frames = self.frames.copy()
            self.frames[mask] = frames[mask]
            self.seen = np.where(mask, 1, self.seen)


class DelayObservations(_History):
    """``delay_observations_v0``: the frame of ``delay`` steps ago, zeros before there is one."""

    def __init__(self, env: BatchedEnv, delay: int) -> None:
        super().__init__(env, int(delay) + 1)

    def observe_reset(self, obs: np.ndarray, mask: np.ndarray) -> np.ndarray:
        self._push(obs, mask)
        return self._current()

    def observe_step(self, obs: np.ndarray) -> np.ndarray:
        self._push(obs)
        return self._current()

    def _current(self) -> np.ndarray:
        old = self.frames[:, :, 0]
        ready = (self.seen >= self.size).reshape(-1, *([1] * (old.ndim - 1)))
        return np.where(ready, old, np.zeros_like(old))


class MaxObservation(_History):
    """``max_observation_v0``: elementwise maximum of the last ``memory`` frames.

    At a reset all slots hold the first frame, so the maximum runs over the frames since
    the reset only, as SuperSuit's.
    """

    def __init__(self, env: BatchedEnv, memory: int) -> None:
        super().__init__(env, memory)

    def observe_reset(self, obs: np.ndarray, mask: np.ndarray) -> np.ndarray:
        frames = self.frames.copy()
        frames[mask] = np.repeat(obs[mask][:, :, None], self.size, axis=2)
        self.frames = frames
        return np.asarray(self.frames.max(axis=2))

    def observe_step(self, obs: np.ndarray) -> np.ndarray:
        self._push(obs)
        return np.asarray(self.frames.max(axis=2))


class FrameSkip(BatchedWrapper):
    """``frame_skip_v0`` with an int ``num_frames``: each action repeated, rewards summed.

    A copy that finishes during the repeats keeps the observations, done flags and winner
    code of the step it finished on (SuperSuit stops stepping it there), while the core
    steps the others on.
    """

    def __init__(self, env: BatchedEnv, num_frames: Any, default_action: Any = None) -> None:
        super().__init__(env)
        if not isinstance(num_frames, int):
            raise Unsupported(
                f"frame_skip_v0 is batched for an int num_frames only, not {num_frames!r}"
                f" (random skips come from each copy's own generator)"
            )
        self.num_frames = num_frames

    def step(self, actions: np.ndarray) -> Any:
        actions = np.asarray(actions)
        total: Any = 0.0
        result: list[Any] | None = None  # obs, terminated, truncated, winner
        ended = np.zeros(self.n_copies, dtype=bool)
        for _ in range(self.num_frames):
            out = self.env.step(actions)
            if not isinstance(out, (tuple, list)) or len(out) != 5:
                return out
            obs, rewards, terminated, truncated, winner = (np.asarray(x) for x in out)
            total = total + np.where(ended[:, None], 0.0, rewards)
            if result is None:
                result = [obs, terminated, truncated, winner]
            else:  # a copy that ended keeps what its last step returned, as SuperSuit's
                go = ~ended
                for i, new in enumerate((obs, terminated, truncated, winner)):
                    keep = go.reshape(-1, *([1] * (new.ndim - 1)))
                    result[i] = np.where(keep, new, result[i])
            ended |= (terminated | truncated).all(axis=1)
            if ended.all():
                break
        assert result is not None  # num_frames >= 1
        obs, terminated, truncated, winner = result
        return obs, total, terminated, truncated, winner


class ClipActions(BatchedWrapper):
    """``clip_actions_v0``: Box actions clipped to the action space."""

    def __init__(self, env: BatchedEnv) -> None:
        super().__init__(env)
        self._space = _box(env.action_space, "action", "clip_actions_v0")

    def action(self, actions: np.ndarray) -> np.ndarray:
        return np.clip(actions, self._space.low, self._space.high)


class ScaleActions(BatchedWrapper):
    """``scale_actions_v0``: Box actions multiplied by ``scale`` (the space scaled too)."""

    def __init__(self, env: BatchedEnv, scale: float) -> None:
        super().__init__(env)
        space = _box(env.action_space, "action", "scale_actions_v0")
        self.scale = scale
        self.action_space = gym.spaces.Box(low=space.low * scale, high=space.high * scale)

    def action(self, actions: np.ndarray) -> np.ndarray:
        return np.asarray(actions) * self.scale


class NanZeros(BatchedWrapper):
    """``nan_zeros_v0``: an action row holding a NaN becomes all zeros."""

    def action(self, actions: np.ndarray) -> np.ndarray:
        if not np.issubdtype(actions.dtype, np.floating):
            return actions
        bad = np.isnan(actions).reshape(*actions.shape[:2], -1).any(axis=2)
        if not bad.any():
            return actions
        out = actions.copy()
        out[bad] = 0
        return out


class ClipReward(BatchedWrapper):
    """``clip_reward_v0``: each reward clipped to ``[lower_bound, upper_bound]``."""

    def __init__(self, env: BatchedEnv, lower_bound: float = -1, upper_bound: float = 1) -> None:
        super().__init__(env)
        self.lower, self.upper = lower_bound, upper_bound

    def reward(self, rewards: np.ndarray) -> np.ndarray:
        return np.maximum(np.minimum(rewards, self.upper), self.lower)


class NormalizeObs(BatchedWrapper):
    """``normalize_obs_v0``: observations mapped from their Box bounds to [env_min, env_max]."""

    def __init__(self, env: BatchedEnv, env_min: float = 0.0, env_max: float = 1.0) -> None:
        super().__init__(env)
        space = _box(env.observation_space, "observation", "normalize_obs_v0")
        if not (np.isfinite(space.low).all() and np.isfinite(space.high).all()):
            raise ConfigError(
                "env wrapper normalize_obs_v0 does not fit this env: its observations have "
                "infinite bounds"
            )
        self._low, self._size = space.low, space.high - space.low
        self.env_min, self.env_max = float(env_min), float(env_max)
        self.observation_space = gym.spaces.Box(
            np.float64(env_min).astype(space.dtype),
            np.float64(env_max).astype(space.dtype),
            shape=space.shape,
            dtype=space.dtype,
        )

    def observe_step(self, obs: np.ndarray) -> np.ndarray:
        new_size = self.env_max - self.env_min
        return np.asarray((obs - self._low) / self._size * new_size + self.env_min)


class CastObs(BatchedWrapper):
    """``dtype_v0``: observations cast to ``dtype``."""

    def __init__(self, env: BatchedEnv, dtype: str) -> None:
        super().__init__(env)
        space = _box(env.observation_space, "observation", "dtype_v0")
        self.dtype = np.dtype(dtype)
        self.observation_space = gym.spaces.Box(
            space.low.astype(self.dtype), space.high.astype(self.dtype), dtype=self.dtype
        )

    def observe_step(self, obs: np.ndarray) -> np.ndarray:
        return obs.astype(self.dtype)


class ReshapeObs(BatchedWrapper):
    """``reshape_v0`` and ``flatten_v0``: each agent's observation reshaped."""

    def __init__(self, env: BatchedEnv, shape: Sequence[int]) -> None:
        super().__init__(env)
        space = _box(env.observation_space, "observation", "reshape_v0")
        self.shape = tuple(int(s) for s in shape)
        if int(np.prod(self.shape)) != int(np.prod(space.shape)):
            raise ConfigError(
                f"env wrapper reshape_v0 does not fit this env: shape {list(self.shape)} does "
                f"not hold the {int(np.prod(space.shape))} values of {space.shape}"
            )
        self.observation_space = gym.spaces.Box(
            space.low.reshape(self.shape), space.high.reshape(self.shape), dtype=space.dtype
        )

    def observe_step(self, obs: np.ndarray) -> np.ndarray:
        return obs.reshape(*obs.shape[:2], *self.shape)
