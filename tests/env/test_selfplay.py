from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from spwrap import TeamSpec
from spwrap.builtin.toy import StillBot, ToyTag
from spwrap.env.copies import FixedOpponents
from spwrap.env.opponents import OpponentBatch
from spwrap.env.vec.gym_view import SelfPlayEnv
from spwrap.env.vec.selfplay import SelfPlayVecEnv
from spwrap.errors import TeamSpecError
from spwrap.policies.frozen import RandomOpponent

SPEC = TeamSpec({"predator": "predator_*", "prey": "prey_*"})


class Counting:
    """An opponent that records every act() call."""

    def __init__(self, inner):
        self.inner = inner
        self.calls: list[int] = []

    def act(self, obs, deterministic=False):
        self.calls.append(len(obs))
        return self.inner.act(obs, deterministic)


class Mover:
    """Discrete toy bot: always moves in one direction (0 left, 2 right)."""

    def __init__(self, action):
        self.action = action

    def act(self, obs, deterministic=False):
        return np.full(len(obs), self.action)


def venv_for(learner, opponent, n=2, **kw):
    return SelfPlayVecEnv(
        [lambda: ToyTag(**kw)] * n,
        SPEC,
        learner,
        FixedOpponents({t: opponent for t in ("predator", "prey") if t != learner}),
    )


@pytest.mark.parametrize("continuous", [False, True])
@pytest.mark.parametrize("learner", ["predator", "prey"])
def test_gym_view_passes_gymnasium_and_sb3_checkers(continuous, learner):
    env = ToyTag(continuous=continuous, randomize=True)
    other = "prey" if learner == "predator" else "predator"
    pool = FixedOpponents({other: RandomOpponent(env.action_space(f"{other}_0"), seed=0)})
    view = SelfPlayEnv(env, SPEC, learner, pool)
    gym_check_env(view, skip_render_check=True)
    sb3_check_env(view, warn=True)


def test_gym_view_needs_one_agent_learner():
    with pytest.raises(TeamSpecError, match="one agent"):
        SelfPlayEnv(ToyTag(n_prey=2), SPEC, "prey", FixedOpponents({}))


def test_slots_spaces_and_asymmetric_observations():
    v = venv_for("prey", StillBot(gym.spaces.Discrete(3)), n=3, n_predators=2, n_prey=3)
    assert v.num_envs == 9 and v.k == 3
    assert v.observation_space.shape == (2 + 2,)
    v2 = venv_for("predator", StillBot(gym.spaces.Discrete(3)), n=3, n_predators=2, n_prey=3)
    assert v2.num_envs == 6 and v2.observation_space.shape == (3 + 3,)
    assert v.reset().shape == (9, 4) and v2.reset().shape == (6, 6)


def test_autoreset_contract_on_catch_and_time_limit():
    # prey moves left into a still predator: caught (terminated, not truncated)
    v = venv_for("prey", StillBot(gym.spaces.Discrete(3)), n=1, size=3, max_cycles=20)
    first = v.reset()
    for step in range(10):
        obs, rew, done, info = v.step(np.array([0]))
        if done[0]:
            break
    assert done[0] and step == 2  # positions 3 -> 2 -> 1 -> 0.0: caught at distance <= 0.5
    assert info[0]["TimeLimit.truncated"] is False
    assert rew[0] == -10.0
    assert info[0]["terminal_observation"][0] == pytest.approx(0.0)
    np.testing.assert_allclose(obs[0], first[0])  # already the next episode's first obs
    assert info[0]["outcome"]["winner"] == "predator" and not info[0]["is_success"]
    assert info[0]["episode"]["l"] == 3 and info[0]["episode"]["r"] == pytest.approx(1 + 1 - 10)
    # prey runs right, predator stays: time limit (truncated), prey wins
    v = venv_for("prey", StillBot(gym.spaces.Discrete(3)), n=1, size=6, max_cycles=5)
    v.reset()
    for _ in range(5):
        obs, rew, done, info = v.step(np.array([2]))
    assert done[0] and info[0]["TimeLimit.truncated"] is True and rew[0] == 10.0
    assert info[0]["outcome"]["winner"] == "prey" and info[0]["is_success"]
    assert info[0]["outcome"]["opponents"] == {"predator": "StillBot"}


def test_agents_leaving_mid_episode_are_masked():
    # two prey; predator runs right and catches them one by one (leave=True)
    v = venv_for("prey", Mover(2), n=1, n_prey=2, size=4, max_cycles=30, leave=True)
    v.reset()
    # prey_0 walks into the predator, prey_1 stays at the far end and is caught later
    saw_masked = False
    for _ in range(30):
        obs, rew, done, info = v.step(np.array([0, 1]))
        if done[0]:
            break
        if not np.any(obs[0]):
            # masked slot: zero obs; the catch step carries the -10, later steps reward 0
            assert rew[0] == (0.0 if saw_masked else -10.0) and not done[0]
            assert np.any(obs[1])  # the other prey still plays
            saw_masked = True
    assert saw_masked and done.all()
    assert info[0]["outcome"]["winner"] == "predator"
    assert info[0]["terminal_observation"].any()  # the real last obs, not the mask


def test_one_batched_call_per_opponent_per_step():
    bot = Counting(RandomOpponent(gym.spaces.Discrete(3), seed=0))
    v = venv_for("predator", bot, n=8, n_predators=1, n_prey=3)
    v.reset()
    for _ in range(5):
        v.step(np.ones(8, dtype=np.int64))
    assert len(bot.calls) == 5 and all(c <= 24 for c in bot.calls) and bot.calls[0] == 24


def test_opponent_batch_calls_each_opponent_once_and_routes_actions_back():
    class Echo(Counting):
        def __init__(self, shift):
            super().__init__(None)
            self.shift = shift
            self.flags = []

        def act(self, obs, deterministic=False):
            self.calls.append(len(obs))
            self.flags.append(deterministic)
            return obs[:, 0] + self.shift

    a, b = Echo(100), Echo(200)
    batch = OpponentBatch[tuple[int, str]]()
    for key, opp, x, det in [
        ((0, "p0"), a, 1.0, False),
        ((0, "p1"), b, 2.0, False),
        ((1, "p0"), a, 3.0, False),
        ((1, "p1"), a, 4.0, True),  # the same opponent, deterministic: its own call
    ]:
        batch.add(key, opp, np.array([x, 0.0]), det)
    acts = batch.act()
    assert acts == {(0, "p0"): 101.0, (0, "p1"): 202.0, (1, "p0"): 103.0, (1, "p1"): 104.0}
    assert a.calls == [2, 1] and a.flags == [False, True] and b.calls == [1]
    seen = []
    batch = OpponentBatch[str]()
    batch.add("x", a, np.array([1.0, 0.0]), False)
    batch.add("y", a, np.array([np.nan, 0.0]), False)
    batch.act(nonfinite=lambda rows, keys: seen.append((rows.shape, list(keys))))
    assert seen == [((2, 2), ["x", "y"])]


class Labelled:
    """Pool that hands out a new label on every pick."""

    def __init__(self):
        self.n = 0

    def pick(self, team):
        self.n += 1
        return f"v{self.n}", StillBot(gym.spaces.Discrete(3))


@pytest.mark.parametrize("switch", ["episode", "rollout"])
def test_opponent_switching(switch):
    pool = Labelled()
    v = SelfPlayVecEnv(
        [lambda: ToyTag(size=3, max_cycles=4)] * 2, SPEC, "prey", pool, switch=switch
    )
    v.reset()
    assert pool.n == 2
    for _ in range(4):
        _, _, done, info = v.step(np.array([2, 2]))
    assert done.all()
    assert pool.n == (4 if switch == "episode" else 2)
    v.resample_opponents()
    assert pool.n == (6 if switch == "episode" else 4)


def test_box_actions_and_seeded_resets():
    v = SelfPlayVecEnv(
        [lambda: ToyTag(continuous=True, randomize=True)] * 3,
        SPEC,
        "predator",
        FixedOpponents({"prey": RandomOpponent(gym.spaces.Box(-1, 1, (1,), np.float32), 0)}),
    )
    v.seed(5)
    a = v.reset()
    v.seed(5)
    b = v.reset()
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a[0], a[1])  # each copy has its own seed
    obs, rew, done, info = v.step(np.zeros((3, 1), np.float32))
    assert obs.shape == (3, 4) and rew.dtype == np.float32
    assert v.get_attr("size") == [6.0, 6.0, 6.0]
    assert v.env_method("observation_space", "prey_0")[0].shape == (3,)


def test_team_spaces_must_match_for_parameter_sharing():
    class Odd(ToyTag):
        def observation_space(self, agent):
            if agent == "prey_1":
                return gym.spaces.Box(0, 1, (9,), np.float32)
            return super().observation_space(agent)

    with pytest.raises(TeamSpecError, match="one observation space"):
        SelfPlayVecEnv([lambda: Odd(n_prey=2)], SPEC, "predator", FixedOpponents({}))


def test_masked_agents_get_no_reward_even_if_the_env_reports_one():
    class Chatty(ToyTag):
        """Reports a reward of 5 for every agent, alive or gone."""

        def step(self, actions):
            obs, rew, term, trunc, info = super().step(actions)
            return obs, {a: 5.0 for a in self.possible_agents}, term, trunc, info

    v = SelfPlayVecEnv(
        [lambda: Chatty(n_prey=2, size=4, max_cycles=30, leave=True)],
        SPEC,
        "prey",
        FixedOpponents({"predator": Mover(2)}),
    )
    v.reset()
    left = False
    for _ in range(30):
        obs, rew, done, _ = v.step(np.array([0, 1]))
        if done[0]:
            break
        if not np.any(obs[0]):
            assert rew[0] == (0.0 if left else 5.0)  # the leaving step still counts
            left = True
    assert left
