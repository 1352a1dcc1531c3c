"""The built-in backends' learners: SB3 PPO and SAC made from their parameter models
(:mod:`spwrap.builtin.sb3.register` registers them and loads them back from a checkpoint) as
:class:`~spwrap.builtin.sb3.learner.SB3Learner`, with the keyword arguments every SB3-style
on-policy or off-policy model takes (:func:`rollout_kwargs`, :func:`off_policy_kwargs`,
used by sb3-contrib's TRPO and TQC too); :class:`LearnerNormalize`, the ``VecNormalize`` a learner
with ``algo.normalize_obs`` or ``algo.normalize_reward`` learns through.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from spwrap.builtin.sb3.learner import SB3Learner, mlp_policy_kwargs
from spwrap.builtin.sb3.params import (
    OffPolicyParams,
    OnPolicyParams,
    PPOParams,
    SACParams,
    rollout_length,
)
from spwrap.policies.running_stats import batch_moments


def rollout_kwargs(params: OnPolicyParams, venv: VecEnv, steps_hint: int | None) -> dict[str, Any]:
    """The keyword arguments of an SB3-style on-policy model (PPO, TRPO) that come from
    :class:`~spwrap.builtin.sb3.params.OnPolicyParams`: the rollout's ``n_steps``
    (:func:`rollout_length`), the minibatch capped at the rollout, the MLP policy."""
    n_steps = rollout_length(params.n_steps, steps_hint, venv.num_envs)
    return dict(
        learning_rate=params.learning_rate,
        n_steps=n_steps,
        batch_size=min(params.batch_size, n_steps * venv.num_envs),
        gamma=params.gamma,
        gae_lambda=params.gae_lambda,
        device=params.device,
        policy_kwargs=mlp_policy_kwargs(params.net_arch, params.activation),
    )


def off_policy_kwargs(params: OffPolicyParams) -> dict[str, Any]:
    """The keyword arguments of an SB3-style off-policy model (SAC, TQC) that come from
    :class:`~spwrap.builtin.sb3.params.OffPolicyParams`."""
    return dict(
        learning_rate=params.learning_rate,
        buffer_size=params.buffer_size,
        batch_size=params.batch_size,
        gamma=params.gamma,
        tau=params.tau,
        learning_starts=params.learning_starts,
        train_freq=params.train_freq,
        gradient_steps=params.gradient_steps,
        ent_coef=params.ent_coef,
        device=params.device,
        policy_kwargs=mlp_policy_kwargs(params.net_arch, params.activation),
    )


class _RunningMeanStd(RunningMeanStd):
    """SB3's running statistics with the batch moments computed in one pass
    (:func:`spwrap.policies.running_stats.batch_moments`: the same values as ``np.mean``/``np.var``)."""

    def update(self, arr: np.ndarray) -> None:
        mean, var = batch_moments(arr)
        self.update_from_moments(mean, var, arr.shape[0])


class LearnerNormalize(VecNormalize):
    """SB3's ``VecNormalize`` with the same numbers in fewer numpy calls: the moments of each
    batch computed once (:class:`_RunningMeanStd`), the clips as two ufuncs, no copy of an
    observation array that is replaced anyway (tests/builtin/sb3/test_learner_normalize.py compares the
    two bit for bit)."""

    def __init__(self, venv: VecEnv, **kwargs: Any) -> None:
        super().__init__(venv, **kwargs)
        shape = tuple(venv.observation_space.shape or ())
        # Box observations only (make_arch refuses others); kept when norm_obs is off too,
        # so that the checkpoint has the same tensors either way
        self.obs_rms = _RunningMeanStd(shape=shape)  # type: ignore[assignment]  # SB3 types it as Dict's
        self.ret_rms = _RunningMeanStd(shape=())

    def _normalize_obs(self, obs: np.ndarray, obs_rms: RunningMeanStd) -> np.ndarray:
        x = (obs - obs_rms.mean) / np.sqrt(obs_rms.var + self.epsilon)
        return np.minimum(np.maximum(x, -self.clip_obs), self.clip_obs)  # = np.clip

    def normalize_obs(self, obs: Any) -> Any:
        """As SB3's, without its ``deepcopy`` of an array that is replaced anyway."""
        rms = self.obs_rms
        if self.norm_obs and isinstance(obs, np.ndarray) and isinstance(rms, RunningMeanStd):
            return self._normalize_obs(obs, rms).astype(np.float32)
        return super().normalize_obs(obs)

    def normalize_reward(self, reward: np.ndarray) -> np.ndarray:
        if self.norm_reward:
            bound = self.clip_reward
            reward = reward / np.sqrt(self.ret_rms.var + self.epsilon)
            reward = np.minimum(np.maximum(reward, -bound), bound)
        return reward.astype(np.float32)


def normalized(venv: VecEnv, params: PPOParams | SACParams) -> VecEnv:
    """``venv`` under SB3's ``VecNormalize`` when ``algo.normalize_obs`` or
    ``algo.normalize_reward`` is set (the learner's slots only: opponents inside the
    self-play env see raw observations and apply their own versions' statistics)."""
    if not (params.normalize_obs or params.normalize_reward):
        return venv
    return LearnerNormalize(
        venv,
        norm_obs=params.normalize_obs,
        norm_reward=params.normalize_reward,
        clip_obs=params.clip_obs,
        clip_reward=params.clip_reward,
        gamma=params.gamma,
    )


def ppo_learner(venv: VecEnv, params: PPOParams, seed: int, steps_hint: int | None) -> SB3Learner:
    """A new SB3 PPO model on ``venv`` (under :func:`normalized`), as an :class:`SB3Learner`;
    the backend's factories are :data:`spwrap.builtin.sb3.register.make_ppo` and ``load_ppo``."""
    model = PPO(
        "MlpPolicy",
        normalized(venv, params),
        seed=seed,
        verbose=0,
        n_epochs=params.n_epochs,
        clip_range=params.clip_range,
        ent_coef=params.ent_coef,
        vf_coef=params.vf_coef,
        max_grad_norm=params.max_grad_norm,
        **rollout_kwargs(params, venv, steps_hint),
    )
    return SB3Learner(model)


def sac_learner(venv: VecEnv, params: SACParams, seed: int, steps_hint: int | None) -> SB3Learner:
    """A new SB3 SAC model on ``venv`` (under :func:`normalized`), as an :class:`SB3Learner`;
    the backend's factories are :data:`spwrap.builtin.sb3.register.make_sac` and ``load_sac``."""
    model = SAC(
        "MlpPolicy", normalized(venv, params), seed=seed, verbose=0, **off_policy_kwargs(params)
    )
    return SB3Learner(model)
