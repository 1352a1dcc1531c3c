from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from spwrap.builtin.sb3.register import PPOParams, SACParams, make_ppo, make_sac
from spwrap.builtin.toy import ToyTag
from spwrap.env.copies import FixedOpponents
from spwrap.env.vec.selfplay import SelfPlayVecEnv
from spwrap.policies.frozen import FrozenPolicy, RandomOpponent

TEAMS = {"predator": ["predator_0"], "prey": ["prey_0"]}


def _venv(continuous):
    env = ToyTag(continuous=continuous)
    opp = FixedOpponents({"predator": RandomOpponent(env.action_space("predator_0"), 0)})
    return SelfPlayVecEnv([lambda: ToyTag(continuous=continuous)] * 2, TEAMS, "prey", opp)


@pytest.mark.parametrize(
    "algo, continuous",
    [("ppo", False), ("ppo", True), pytest.param("sac", True, marks=pytest.mark.slow)],
)
def test_frozen_policy_matches_sb3_predict(algo, continuous):
    venv = _venv(continuous)
    if algo == "ppo":
        learner = make_ppo(venv, PPOParams(n_epochs=1), seed=0, steps_hint=64)
    else:
        learner = make_sac(venv, SACParams(learning_starts=8, buffer_size=500), seed=0)
    learner.learn(64)
    tensors, arch = learner.export()
    frozen = FrozenPolicy(tensors, arch, seed=0)
    obs = np.random.default_rng(1).random((32, *venv.observation_space.shape), dtype=np.float32)
    expected, _ = learner.model.predict(obs, deterministic=True)
    np.testing.assert_allclose(frozen.act(obs, deterministic=True), expected, atol=1e-5)
    # the export is a copy: training further does not change the frozen policy
    learner.learn(64)
    np.testing.assert_allclose(frozen.act(obs, deterministic=True), expected, atol=1e-5)
    venv.close()


@pytest.mark.parametrize("continuous", [False, True])
def test_batched_inference_equals_per_agent(continuous):
    venv = _venv(continuous)
    learner = make_ppo(venv, PPOParams(), seed=0, steps_hint=64)
    frozen = FrozenPolicy(*learner.export())
    obs = np.random.default_rng(2).random((17, 3), dtype=np.float32)
    batched = frozen.act(obs, deterministic=True)
    single = np.concatenate([frozen.act(obs[i : i + 1], deterministic=True) for i in range(17)])
    np.testing.assert_allclose(batched, single, atol=1e-6)
    venv.close()


def test_stochastic_actions_follow_the_distribution():
    arch = {
        "format": "spwrap.mlp/1",
        "dist": "categorical",
        "n_hidden": 0,
        "activation": "tanh",
        "obs_shape": [1],
        "n_actions": 2,
    }
    pol = FrozenPolicy(
        {"head.weight": np.zeros((2, 1)), "head.bias": np.log([0.2, 0.8])}, arch, seed=0
    )
    acts = pol.act(np.zeros((20000, 1), np.float32))
    assert abs(acts.mean() - 0.8) < 0.02
    np.testing.assert_allclose(pol.action_probs(np.zeros((1, 1))), [[0.2, 0.8]], atol=1e-6)


def test_random_opponent_stays_in_space():
    box = gym.spaces.Box(-2, 3, (2,), np.float32)
    acts = RandomOpponent(box, seed=0).act(np.zeros((100, 4)))
    assert acts.shape == (100, 2) and acts.min() >= -2 and acts.max() <= 3
    d = RandomOpponent(gym.spaces.Discrete(4), seed=0).act(np.zeros((100, 1)))
    assert set(d.tolist()) == {0, 1, 2, 3}


def test_an_empty_batch_gives_no_actions():
    from spwrap.policies.frozen import make_arch

    obs_space = gym.spaces.Box(-1, 1, (3,))
    for act_space, dist in (
        (gym.spaces.Discrete(4), "categorical"),
        (gym.spaces.Box(-1, 1, (2,)), "gaussian"),
    ):
        n_out = 4 if dist == "categorical" else 2
        tensors = {
            "hidden.0.weight": np.ones((5, 3)),
            "hidden.0.bias": np.zeros(5),
            "head.weight": np.ones((n_out, 5)),
            "head.bias": np.zeros(n_out),
            "log_std": np.zeros(2),
        }
        pol = FrozenPolicy(tensors, make_arch(obs_space, act_space, dist, 1, "tanh"))
        assert len(pol.act(np.zeros((0, 3), dtype=np.float32))) == 0


@pytest.mark.parametrize("algo, continuous", [("ppo", False), ("ppo", True), ("sac", True)])
def test_a_row_sampled_with_its_own_generator_depends_on_nothing_else(algo, continuous):
    """rngs=: each row's noise comes from its own generator, so a row acts the same alone
    or in any batch; without it the policy's own generator samples the batch as before."""
    venv = _venv(continuous)
    if algo == "ppo":
        learner = make_ppo(venv, PPOParams(n_epochs=1), seed=0, steps_hint=64)
    else:
        learner = make_sac(venv, SACParams(learning_starts=8, buffer_size=500), seed=0)
    frozen = FrozenPolicy(*learner.export(), seed=0)
    obs = np.random.default_rng(3).random((5, 3), dtype=np.float32)

    def gens(*seeds):
        return [np.random.default_rng(s) for s in seeds]

    batch = frozen.act(obs, rngs=gens(10, 11, 12, 13, 14))
    alone = np.concatenate([frozen.act(obs[i : i + 1], rngs=gens(10 + i)) for i in range(5)])
    np.testing.assert_array_equal(batch, alone)
    other = frozen.act(obs[::-1], rngs=gens(14, 13, 12, 11, 10))[::-1]
    np.testing.assert_array_equal(batch, other)  # the order of the rows does not matter
    assert not np.array_equal(batch, frozen.act(obs, rngs=gens(20, 21, 22, 23, 24)))
    with pytest.raises(ValueError, match="2 generators for 5 observations"):
        frozen.act(obs, rngs=gens(1, 2))
    a = FrozenPolicy(*learner.export(), seed=7).act(obs)
    b = FrozenPolicy(*learner.export(), seed=7).act(obs)
    np.testing.assert_array_equal(a, b)
    venv.close()
