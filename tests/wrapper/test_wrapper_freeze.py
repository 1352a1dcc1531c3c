"""freeze_model: SB3 models of every MLP family into the archive's format, or one clear error."""

from __future__ import annotations

from functools import partial

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import A2C, DDPG, DQN, PPO, SAC, TD3
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.envs import SimpleMultiObsEnv
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import (
    DummyVecEnv,
    VecCheckNan,
    VecFrameStack,
    VecMonitor,
    VecNormalize,
)

from spwrap import SelfPlayWrapper
from spwrap.policies.freeze import FreezeError, freeze_model
from spwrap.policies.frozen import FrozenPolicy
from spwrap.policies.normalize import OBS_PREFIX
from spwrap.storage.archive import Archive
from spwrap.storage.store import RunStore
from spwrap_mpe.simple_tag import simple_tag

SIMPLE_TAG = simple_tag()  # mpe2 1.2: simple_tag_v4, before: simple_tag_v3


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
    info = archive.register(archive.write("team", 0, 0, 0, tensors, arch))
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
            lambda: PPO(
                "MultiInputPolicy",
                VecNormalize(DummyVecEnv([SimpleMultiObsEnv]), norm_obs_keys=["vec"]),
            ),
            "VecNormalize over Dict observations",
        ),
        (
            lambda: PPO(
                "MlpPolicy", VecFrameStack(VecNormalize(make_vec_env("Pendulum-v1", 1)), 2)
            ),
            "VecFrameStack above VecNormalize",
        ),
        (lambda: object(), "not a Stable-Baselines3 model"),
    ],
    ids=[
        "activation",
        "extractor",
        "ppo-gsde",
        "sac-gsde",
        "dqn",
        "vecnormalize-dict",
        "vecnormalize-below-framestack",
        "object",
    ],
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


# --- VecNormalize: the version carries the observation statistics -----------------------
TEAMS = {"predator": "adversary_*", "prey": "agent_*"}
ENV_FN = partial(
    SIMPLE_TAG.parallel_env,
    num_good=1,
    num_adversaries=1,
    num_obstacles=0,
    max_cycles=25,
    continuous_actions=True,
)


def normalized_model(sp: SelfPlayWrapper, algo: type, **vn_kwargs):
    """A predator model under VecNormalize over the wrapper's VecEnv (PPO: with a wrapper
    above VecNormalize, SAC: with one below it), and the VecNormalize."""
    if algo is PPO:
        vn = VecNormalize(sp.vec_env("predator"), **vn_kwargs)
        model = PPO(
            "MlpPolicy", VecCheckNan(vn), n_steps=32, batch_size=32, n_epochs=1, seed=0, **small()
        )
    else:
        vn = VecNormalize(VecMonitor(sp.vec_env("predator")), **vn_kwargs)
        model = SAC("MlpPolicy", vn, learning_starts=16, seed=0, **off_policy())
    return model, vn


def open_archive(run_dir):
    store = RunStore(run_dir / "run.db")
    return Archive(run_dir, store), store


@pytest.mark.parametrize("algo", [PPO, SAC], ids=["ppo", "sac"])
def test_a_model_under_vecnormalize_freezes_with_its_statistics_as_a_snapshot(tmp_path, algo):
    run = tmp_path / "run"
    sp = SelfPlayWrapper(ENV_FN, TEAMS, sampler="cyclic", run_dir=run, n_envs=2)
    try:
        sp.add_version(
            "prey", PPO("MlpPolicy", sp.vec_env("prey"), n_steps=8, batch_size=16, seed=0)
        )
        model, vn = normalized_model(sp, algo)
        model.learn(64)
        assert vn.obs_rms.count > 1  # the statistics moved off their start
        obs = obs_batch(model.observation_space, n=200)
        want, _ = model.predict(vn.normalize_obs(obs), deterministic=True)
        want = np.asarray(want)
        tensors, arch = freeze_model(model)
        assert arch["obs_norm"] is True
        got = FrozenPolicy(tensors, arch).act(obs, deterministic=True)
        np.testing.assert_allclose(got, want.reshape(got.shape), rtol=0, atol=1e-5)
        raw, _ = model.predict(obs, deterministic=True)  # not what the model acts on
        assert not np.allclose(got, np.asarray(raw).reshape(got.shape), atol=1e-3)
        mean, var = vn.obs_rms.mean.copy(), vn.obs_rms.var.copy()
        vid = sp.add_version("predator", model)
        model.learn(64)  # moves the VecNormalize's statistics, not the saved version's
        assert not np.allclose(vn.obs_rms.mean, mean)
        later = sp.add_version("predator", model)
    finally:
        sp.close()
    archive, store = open_archive(run)
    try:
        saved, _ = archive.load(vid)
        np.testing.assert_array_equal(saved[f"{OBS_PREFIX}.mean"], mean)
        np.testing.assert_array_equal(saved[f"{OBS_PREFIX}.var"], var)
        assert saved[f"{OBS_PREFIX}.clip"].item() == vn.clip_obs
        assert saved[f"{OBS_PREFIX}.epsilon"].item() == vn.epsilon
        policy = archive.policy(vid)  # read back, hash-checked
        np.testing.assert_array_equal(policy.act(obs, deterministic=True), got)
        newer = archive.policy(later).obs_norm
        assert newer is not None
        np.testing.assert_array_equal(newer.mean, vn.obs_rms.mean)
    finally:
        store.close()


def test_vecnormalize_without_norm_obs_carries_nothing(tmp_path):
    sp = SelfPlayWrapper(ENV_FN, TEAMS, sampler="cyclic", run_dir=tmp_path / "run", n_envs=2)
    try:
        sp.add_version(
            "prey", PPO("MlpPolicy", sp.vec_env("prey"), n_steps=8, batch_size=16, seed=0)
        )
        model, _ = normalized_model(sp, PPO, norm_obs=False)
        model.learn(64)
        tensors, arch = freeze_model(model)
        assert "obs_norm" not in arch and not any(k.startswith(OBS_PREFIX) for k in tensors)
        obs = obs_batch(model.observation_space, n=200)
        want, _ = model.predict(obs, deterministic=True)
        got = FrozenPolicy(tensors, arch).act(obs, deterministic=True)
        np.testing.assert_allclose(got, np.asarray(want).reshape(got.shape), rtol=0, atol=1e-5)
        sp.add_version("predator", model)
    finally:
        sp.close()
