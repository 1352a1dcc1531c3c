"""freeze_model: SB3 models of every MLP family into the archive's format, or one clear error."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import A2C, DDPG, DQN, PPO, SAC, TD3
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import VecNormalize

from spwrap.freeze import FreezeError, freeze_model
from spwrap.policies import FrozenPolicy
from spwrap.storage.archive import Archive
from spwrap.storage.store import RunStore


def small() -> dict:
    """Fresh keyword arguments each time: SB3 writes into a model's policy_kwargs."""
    return {"policy_kwargs": {"net_arch": [16, 16]}}


def off_policy() -> dict:
    return {"buffer_size": 1000, **small()}


@pytest.fixture(autouse=True)
def one_torch_thread():
    before = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(before)


def obs_batch(space: gym.spaces.Box, n: int = 32) -> np.ndarray:
    rng = np.random.default_rng(1)
    low = np.maximum(space.low, -5.0)
    high = np.minimum(space.high, 5.0)
    return rng.uniform(low, high, size=(n, *space.shape)).astype(np.float32)


@pytest.mark.parametrize(
    ("algo", "env_id", "kwargs", "dist"),
    [
        (PPO, "Pendulum-v1", small, "gaussian"),
        (PPO, "CartPole-v1", small, "categorical"),
        (A2C, "Pendulum-v1", small, "gaussian"),
        (
            A2C,
            "CartPole-v1",
            lambda: {"policy_kwargs": {"activation_fn": th.nn.ReLU}},
            "categorical",
        ),
        (SAC, "Pendulum-v1", off_policy, "squashed_gaussian"),
        (TD3, "Pendulum-v1", off_policy, "squashed_gaussian"),
        (DDPG, "Pendulum-v1", off_policy, "squashed_gaussian"),
    ],
    ids=["ppo-box", "ppo-discrete", "a2c-box", "a2c-discrete-relu", "sac", "td3", "ddpg"],
)
def test_a_frozen_version_acts_as_the_model(tmp_path, algo, env_id, kwargs, dist):
    model = algo("MlpPolicy", env_id, seed=0, **kwargs())
    tensors, arch = freeze_model(model)
    assert arch["dist"] == dist and arch["algo"] == algo.__name__.lower()
    store = RunStore(tmp_path / "run.db")
    archive = Archive(tmp_path, store)
    info = archive.add("team", 0, 0, 0, tensors, arch)
    policy = Archive(tmp_path, store).policy(info.id)  # read back, hash-checked
    obs = obs_batch(model.observation_space)
    want, _ = model.predict(obs, deterministic=True)
    got = policy.act(obs, deterministic=True)
    np.testing.assert_allclose(got, np.asarray(want).reshape(got.shape), atol=1e-5)
    store.close()


def test_td3_versions_act_deterministically():
    model = TD3("MlpPolicy", "Pendulum-v1", seed=0, **off_policy())
    policy = FrozenPolicy(*freeze_model(model), seed=0)
    obs = obs_batch(model.observation_space)
    np.testing.assert_allclose(
        policy.act(obs), policy.act(obs, deterministic=True), rtol=0, atol=1e-6
    )


class Custom(BaseFeaturesExtractor):
    def __init__(self, space: gym.spaces.Box) -> None:
        super().__init__(space, features_dim=8)
        self.net = th.nn.Linear(int(np.prod(space.shape)), 8)

    def forward(self, obs: th.Tensor) -> th.Tensor:
        return self.net(obs)


@pytest.mark.parametrize(
    ("make", "why"),
    [
        (
            lambda: PPO("MlpPolicy", "Pendulum-v1", policy_kwargs={"activation_fn": th.nn.SiLU}),
            "SiLU",
        ),
        (
            lambda: PPO(
                "MlpPolicy", "Pendulum-v1", policy_kwargs={"features_extractor_class": Custom}
            ),
            "features_extractor is Custom",
        ),
        (lambda: PPO("MlpPolicy", "Pendulum-v1", use_sde=True), "gSDE"),
        (lambda: SAC("MlpPolicy", "Pendulum-v1", use_sde=True, buffer_size=100), "gSDE"),
        (lambda: DQN("MlpPolicy", "CartPole-v1", buffer_size=100), "no actor network"),
        (
            lambda: PPO("MlpPolicy", VecNormalize(make_vec_env("Pendulum-v1", 1))),
            "VecNormalize",
        ),
        (lambda: object(), "not a Stable-Baselines3 model"),
    ],
    ids=["activation", "extractor", "ppo-gsde", "sac-gsde", "dqn", "vecnormalize", "object"],
)
def test_a_policy_spwrap_cannot_store_is_one_line_naming_why(make, why):
    with pytest.raises(FreezeError) as err:
        freeze_model(make())
    msg = str(err.value)
    assert why in msg and "\n" not in msg
    assert "PPO, A2C, SAC, TD3 and DDPG" in msg  # what would be accepted


def test_sb3_contrib_trpo_and_tqc_freeze_recurrent_ppo_does_not():
    contrib = pytest.importorskip("sb3_contrib")
    for algo, env_id, kw in [
        (contrib.TRPO, "CartPole-v1", small()),
        (contrib.TQC, "Pendulum-v1", off_policy()),
    ]:
        model = algo("MlpPolicy", env_id, seed=0, **kw)
        policy = FrozenPolicy(*freeze_model(model))
        obs = obs_batch(model.observation_space)
        want, _ = model.predict(obs, deterministic=True)
        got = policy.act(obs, deterministic=True)
        np.testing.assert_allclose(got, np.asarray(want).reshape(got.shape), atol=1e-5)
    with pytest.raises(FreezeError, match="recurrent"):
        freeze_model(contrib.RecurrentPPO("MlpLstmPolicy", "Pendulum-v1"))
