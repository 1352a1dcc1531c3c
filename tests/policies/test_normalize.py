"""Normalisation statistics: the same numbers as SB3's VecNormalize, stored without pickle."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from safetensors.numpy import load_file, save_file
from stable_baselines3.common.running_mean_std import RunningMeanStd as SB3RunningMeanStd
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from spwrap.errors import ArchiveError
from spwrap.policies.normalize import (
    CLIP_OBS,
    CLIP_REWARD,
    EPSILON,
    GAMMA,
    ObsNormalization,
    ObsNormalizer,
    RewardNormalization,
    restore_vecnormalize,
    vecnormalize_state,
)
from spwrap.policies.running_stats import RunningMeanStd, batch_moments

N_ENVS = 3


class Drift(gym.Env):
    """Observations far from zero mean and unit variance, rewards of varying scale."""

    observation_space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def _obs(self) -> np.ndarray:
        base = np.array([100.0, -3.0, 0.0, 1e-3])
        return (base + self.np_random.normal(size=4) * [10.0, 0.5, 40.0, 1e-4]).astype(np.float32)

    def step(self, action: np.ndarray):
        self.t += 1
        reward = float(self.np_random.normal() * 5 + action[0])
        return self._obs(), reward, False, self.t >= 7, {}


def make_venv(seed: int = 0) -> Any:
    """A VecNormalize over three Drift envs (typed Any: SB3's unions of dict observations)."""
    venv = DummyVecEnv([Drift for _ in range(N_ENVS)])
    venv.seed(seed)
    venv.action_space.seed(seed)
    return VecNormalize(venv, gamma=0.9)


def test_defaults_are_vecnormalize_defaults() -> None:
    venv = VecNormalize(DummyVecEnv([Drift]))
    assert (venv.clip_obs, venv.clip_reward, venv.epsilon, venv.gamma) == (
        CLIP_OBS,
        CLIP_REWARD,
        EPSILON,
        GAMMA,
    )
    assert RunningMeanStd((4,)).count == SB3RunningMeanStd(shape=(4,)).count


def test_running_mean_std_updates_exactly_as_sb3() -> None:
    rng = np.random.default_rng(1)
    ours, theirs = RunningMeanStd((2, 3)), SB3RunningMeanStd(shape=(2, 3))
    for n in (1, 5, 2, 64):
        batch = rng.normal(7.0, 3.0, size=(n, 2, 3)).astype(np.float32)
        ours.update(batch)
        theirs.update(batch)
    np.testing.assert_array_equal(ours.mean, theirs.mean)
    np.testing.assert_array_equal(ours.var, theirs.var)
    assert ours.count == theirs.count and ours.mean.dtype == np.float64


@pytest.mark.parametrize("shape", [(8, 12), (32, 12), (1, 4), (7,), (5, 2, 3), (300, 3)])
@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.int64])
def test_batch_moments_are_numpys_mean_and_var(shape: tuple[int, ...], dtype: type) -> None:
    x: np.ndarray = (np.random.default_rng(9).normal(size=shape) * 100 + 7).astype(dtype)
    mean, var = batch_moments(x)
    for ours, theirs in ((mean, np.mean(x, axis=0)), (var, np.var(x, axis=0))):
        assert np.asarray(ours).dtype == np.asarray(theirs).dtype
        np.testing.assert_array_equal(ours, theirs)


def test_learner_side_follows_a_vecnormalize_rollout_bit_for_bit() -> None:
    venv = make_venv()
    obs_norm = ObsNormalization((4,))
    ret_norm = RewardNormalization(N_ENVS, gamma=0.9)
    norm_obs = venv.reset()
    raw = venv.get_original_obs()
    obs_norm.update(raw)
    ret_norm.reset()
    np.testing.assert_array_equal(obs_norm.normalize(raw), norm_obs)
    for _ in range(20):  # past several episode ends (7 steps each)
        actions = np.array([venv.action_space.sample() for _ in range(N_ENVS)])
        norm_obs, norm_rew, dones, _ = venv.step(actions)
        raw, raw_rew = venv.get_original_obs(), venv.get_original_reward()
        obs_norm.update(raw)
        np.testing.assert_array_equal(obs_norm.normalize(raw), norm_obs)
        np.testing.assert_array_equal(ret_norm.step(raw_rew, dones), norm_rew)
    np.testing.assert_array_equal(obs_norm.rms.mean, venv.obs_rms.mean)
    np.testing.assert_array_equal(obs_norm.rms.var, venv.obs_rms.var)
    np.testing.assert_array_equal(ret_norm.returns, venv.returns)
    assert ret_norm.ret_rms.var == venv.ret_rms.var and obs_norm.rms.count == venv.obs_rms.count


def test_frozen_statistics_normalize_as_vecnormalize_normalize_obs() -> None:
    venv = make_venv()
    venv.reset()
    for _ in range(10):
        venv.step(np.zeros((N_ENVS, 1), np.float32))
    frozen = ObsNormalizer.from_vecnormalize(venv)
    rng = np.random.default_rng(2)
    obs = (rng.normal(size=(50, 4)) * [1e3, 1.0, 40.0, 1e-3]).astype(np.float32)  # some clip
    ours, theirs = frozen.normalize(obs), venv.normalize_obs(obs)
    assert ours.dtype == np.float32 and np.abs(ours).max() == CLIP_OBS
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-6)
    np.testing.assert_allclose(frozen.normalize(obs[0]), venv.normalize_obs(obs[0]), atol=1e-6)


def test_freezing_copies_the_statistics() -> None:
    norm = ObsNormalization((2,))
    norm.update(np.array([[1.0, 2.0], [3.0, 4.0]]))
    frozen = norm.freeze()
    norm.update(np.array([[100.0, 200.0]]))
    assert frozen.mean.tolist() == pytest.approx([2.0, 3.0], abs=1e-3)
    with pytest.raises(ValueError):
        frozen.mean[0] = 5.0  # read-only: a version never changes
    norm.training = False
    norm.update(np.array([[-1e6, 1e6]]))
    assert norm.rms.count == pytest.approx(3.0 + 1e-4)


def test_frozen_statistics_round_trip_through_a_safetensors_file(tmp_path: Path) -> None:
    norm = ObsNormalization((3,), clip=5.0, epsilon=1e-6)
    norm.update(np.random.default_rng(3).normal(size=(9, 3)))
    frozen = norm.freeze()
    tensors = {"head.weight": np.ones((2, 3), np.float32), **frozen.to_tensors()}
    save_file(tensors, str(tmp_path / "v.safetensors"))
    back = ObsNormalizer.from_tensors(load_file(str(tmp_path / "v.safetensors")))
    assert back is not None
    np.testing.assert_array_equal(back.mean, frozen.mean)
    np.testing.assert_array_equal(back.var, frozen.var)
    assert (back.count, back.clip, back.epsilon) == (frozen.count, 5.0, 1e-6)
    obs = np.random.default_rng(4).normal(size=(6, 3))
    np.testing.assert_array_equal(back.normalize(obs), frozen.normalize(obs))


def test_a_version_without_statistics_has_none() -> None:
    assert ObsNormalizer.from_tensors({"head.weight": np.ones((2, 3))}) is None


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda t: t.pop("obs_rms.var"), "lack tensor obs_rms.var"),
        (lambda t: t.update({"obs_rms.var": np.ones(4)}), "has shape (4,), expected (3,)"),
        (lambda t: t.update({"obs_rms.mean": np.array([0, np.nan, 0])}), "NaN or infinite"),
        (lambda t: t.update({"obs_rms.var": -np.ones(3)}), "is negative"),
        (lambda t: t.update({"obs_rms.clip": np.array(0.0)}), "clip must be positive"),
        (lambda t: t.update({"obs_rms.count": np.ones(2)}), "obs_rms.count"),
    ],
)
def test_malformed_statistics_are_archive_errors(edit, message: str) -> None:
    tensors = ObsNormalizer(np.zeros(3), np.ones(3), 10.0).to_tensors()
    edit(tensors)
    with pytest.raises(ArchiveError) as info:
        ObsNormalizer.from_tensors(tensors)
    assert message in str(info.value)


def test_scale_shift_is_normalize_in_float32() -> None:
    frozen = ObsNormalizer(np.array([100.0, -3.0]), np.array([25.0, 1e-4]), 50.0)
    scale, shift = frozen.scale_shift()
    obs = np.random.default_rng(5).normal([100.0, -3.0], [5.0, 0.01], size=(20, 2))
    obs = obs.astype(np.float32)
    approx = np.clip(obs * scale + shift, -CLIP_OBS, CLIP_OBS)
    np.testing.assert_allclose(approx, frozen.normalize(obs), atol=1e-4)


def test_learner_state_resumes_bit_exactly() -> None:
    rng = np.random.default_rng(6)
    batches = [rng.normal(3.0, 2.0, size=(N_ENVS, 4)) for _ in range(12)]
    rewards = [rng.normal(size=N_ENVS) for _ in range(12)]
    dones = [rng.random(N_ENVS) < 0.2 for _ in range(12)]

    def run(obs_n, ret_n, lo, hi):
        outs = []
        for i in range(lo, hi):
            obs_n.update(batches[i])
            outs.append((obs_n.normalize(batches[i]), ret_n.step(rewards[i], dones[i])))
        return outs

    full_obs, full_ret = ObsNormalization((4,)), RewardNormalization(N_ENVS)
    whole = run(full_obs, full_ret, 0, 12)
    obs_n, ret_n = ObsNormalization((4,)), RewardNormalization(N_ENVS)
    first = run(obs_n, ret_n, 0, 5)
    obs_s, ret_s = obs_n.state(), ret_n.state()
    resumed = run(ObsNormalization.from_state(obs_s), RewardNormalization.from_state(ret_s), 5, 12)
    for (a, b), (c, d) in zip(whole, first + resumed):
        np.testing.assert_array_equal(a, c)
        np.testing.assert_array_equal(b, d)


def test_vecnormalize_state_restores_a_fresh_vecnormalize_bit_exactly(tmp_path: Path) -> None:
    def steps(venv: Any, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
        out = []
        for _ in range(n):
            obs, rew, _, _ = venv.step(np.full((N_ENVS, 1), 0.3, np.float32))
            out.append((obs, rew))
        return out

    whole, twin = make_venv(seed=7), make_venv(seed=7)  # the same inner envs, twice
    for venv in (whole, twin):
        venv.reset()
        steps(venv, 5)
    save_file(vecnormalize_state(whole), str(tmp_path / "ckpt.safetensors"))
    resumed: Any = VecNormalize(twin.venv, gamma=0.5, clip_obs=1.0)  # wrong settings, overwritten
    restore_vecnormalize(resumed, load_file(str(tmp_path / "ckpt.safetensors")))
    assert (resumed.gamma, resumed.clip_obs) == (0.9, CLIP_OBS)
    for (a, b), (c, d) in zip(steps(whole, 6), steps(resumed, 6)):
        np.testing.assert_array_equal(a, c)
        np.testing.assert_array_equal(b, d)
    np.testing.assert_array_equal(whole.obs_rms.var, resumed.obs_rms.var)
    assert whole.ret_rms.var == resumed.ret_rms.var


def test_restoring_into_another_env_shape_is_refused() -> None:
    state = vecnormalize_state(make_venv())
    other = VecNormalize(DummyVecEnv([Drift]))
    with pytest.raises(ArchiveError, match="3 env slots, the env has 1"):
        restore_vecnormalize(other, state)
