"""The mpe_tag batched core against mpe2: the same episodes, bit for bit.

The golden test plays :class:`~spwrap_mpe.batched.BatchedTag` beside one
:class:`~spwrap_mpe.tag.TagEpisode` (mpe2's simple_tag) per copy, with the same seeds and
actions, over several episodes a copy (each ending in a catch or a time-out), and asserts
exact equality of observations, rewards, done flags and winners: the core does mpe2's float64
arithmetic in mpe2's order, so nothing needs a tolerance. ``check_batched_core`` checks it
through spwrap's self-play path as any pack's core.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from spwrap.env.batched.apply import batched_unsupported, wrapped_core
from spwrap.env.copies import FixedOpponents
from spwrap.env.vec.batched import BatchedSelfPlayVecEnv
from spwrap.env.wrappers import parse_wrappers
from spwrap.policies.frozen import RandomOpponent
from spwrap.testing import check_batched_core
from spwrap_mpe.batched import PREDATOR_WON, PREY_WON, BatchedTag, TagCoreError
from spwrap_mpe.plugin import MpeTagPack

PACK = MpeTagPack()

#: the pack's settings the golden test plays: 1 vs 1 both action types, bigger teams with
#: obstacles, simple_tag's own reward, and a catch that does not end the episode
#: (the last three are slow-marked: a few seconds each, mostly mpe2's own Python loop)
CASES: list[Any] = [
    {},
    {"continuous_actions": False},
    {"n_predators": 3, "n_prey": 2, "num_obstacles": 2},
    pytest.param(
        {"n_predators": 2, "n_prey": 1, "num_obstacles": 1, "continuous_actions": False},
        marks=pytest.mark.slow,
    ),
    pytest.param(
        {"n_predators": 2, "n_prey": 2, "num_obstacles": 2, "reward": "native"},
        marks=pytest.mark.slow,
    ),
    pytest.param({"end_on_catch": False, "reward": "native"}, marks=pytest.mark.slow),
]


def _play_side_by_side(values: dict[str, Any], copies: int = 4, episodes: int = 2) -> list[int]:
    """Play both; return the winner code of every finished episode of every copy."""
    params = PACK.params({"max_cycles": 40, **values})
    core = BatchedTag(copies, params)
    envs = [PACK.make_env(params) for _ in range(copies)]
    teams = PACK.team_spec(params).resolve(envs[0].possible_agents)
    bots = PACK.scripted_opponents(params)
    space = envs[0].action_space(core.agents[0])
    # copies 0 and 1 chase a prey that keeps still (a catch), 2 and 3 play the evasion bot
    # against a random predator (mostly a time-out); every action gets some noise
    chase = bots["pursuit"]("predator", envs[0].observation_space("adversary_0"), space, 0)
    flee = bots["evasion"]("prey", envs[0].observation_space("agent_0"), space, 0)
    rng = np.random.default_rng(7)
    obs = core.reset(seed=11)
    env_obs = [env.reset(seed=11 + i)[0] for i, env in enumerate(envs)]
    winners: list[int] = []
    played = np.zeros(copies, dtype=np.int64)
    for _ in range(10_000):
        if (played >= episodes).all():
            break
        acts = np.zeros((copies, core.n_agents, *space_shape(space)), dtype=space.dtype)
        for c in range(copies):
            for team, agents in teams.items():
                rows = np.stack([env_obs[c][a] for a in agents])
                ix = [core.agents.index(a) for a in agents]
                if (team == "predator") == (c < 2):
                    bot = chase if team == "predator" else flee
                    acts[c, ix] = bot.act(rows, deterministic=True)
                else:
                    acts[c, ix] = np.stack([space.sample() for _ in agents]) * (c >= 2)
        if params.continuous_actions:  # noise, and out-of-range values the env clips
            acts = (acts + rng.uniform(-0.15, 0.15, acts.shape)).astype(np.float32)
        out = core.step(acts)
        for c, env in enumerate(envs):
            o, r, term, trunc, info = env.step({a: acts[c, j] for j, a in enumerate(core.agents)})
            for j, a in enumerate(core.agents):
                width = o[a].shape[0]
                np.testing.assert_array_equal(out.obs[c, j, :width], o[a], err_msg=a)
                assert not out.obs[c, j, width:].any(), "padding must be zeros"
                assert out.rewards[c, j] == r[a], (a, out.rewards[c, j], r[a])
                assert out.terminated[c, j] == term[a] and out.truncated[c, j] == trunc[a]
            env_obs[c] = o
            if not env.agents:
                name = info[core.agents[0]].get("winner")
                assert core.winner_names[int(out.winner[c])] == name
                winners.append(int(out.winner[c]))
                played[c] += 1
            else:
                assert out.winner[c] == 0
        done = out.terminated[:, 0] | out.truncated[:, 0]
        if done.any():
            obs = core.reset_copies(done)
            for c in np.flatnonzero(done):
                env_obs[c] = envs[c].reset()[0]
                for j, a in enumerate(core.agents):
                    width = env_obs[c][a].shape[0]
                    np.testing.assert_array_equal(obs[c, j, :width], env_obs[c][a])
    assert (played >= episodes).all(), f"episodes did not end: {played}"
    return winners


def space_shape(space: Any) -> tuple[int, ...]:
    return tuple(space.shape or ())


def _case_id(values: Any) -> str:
    return ",".join(f"{k}={x}" for k, x in values.items()) or "defaults"


@pytest.mark.parametrize("values", CASES, ids=_case_id)
def test_the_core_plays_mpe2s_episodes_exactly(values: dict[str, Any]) -> None:
    winners = _play_side_by_side(values)
    assert PREY_WON in winners, "no time-out among the episodes"
    if values.get("end_on_catch", True):
        assert PREDATOR_WON in winners, "no catch among the episodes"


@pytest.mark.parametrize(
    "values",
    [
        {"max_cycles": 40},
        pytest.param({"max_cycles": 40, "continuous_actions": False}, marks=pytest.mark.slow),
        {"max_cycles": 40, "n_predators": 2, "n_prey": 2, "num_obstacles": 1},
    ],
)
def test_the_core_passes_check_batched_core(values: dict[str, Any]) -> None:
    check_batched_core(PACK, values, copies=3, steps=100)


def test_each_agent_has_its_own_observation_space_and_the_rows_are_padded() -> None:
    params = PACK.params({"n_predators": 2, "n_prey": 2, "num_obstacles": 1})
    core = PACK.make_batched_env(params, 2)
    env = PACK.make_env(params)
    for a in env.possible_agents:
        assert core.observation_spaces[a] == env.observation_space(a)  # type: ignore[attr-defined]
    assert core.observation_space.shape == (4 + 2 + 6 + 4,)
    venv = BatchedSelfPlayVecEnv(
        core,
        PACK.team_spec(params),
        "prey",
        FixedOpponents({"predator": RandomOpponent(core.action_space, seed=0)}),
    )
    venv.seed(0)
    assert venv.observation_space == env.observation_space("agent_0")
    assert venv.reset().shape == (4, 14)


def test_finished_copies_stay_frozen_until_reset() -> None:
    core = BatchedTag(2, PACK.params({"max_cycles": 3}))
    core.reset(seed=0)
    acts = np.full((2, 2, 5), 0.5, dtype=np.float32)
    for _ in range(3):
        out = core.step(acts)
    assert out.truncated.all() and (out.winner == PREY_WON).all()
    pos = core.pos.copy()
    again = core.step(acts)
    assert (again.rewards == 0).all() and (core.pos == pos).all() and again.truncated.all()
    obs = core.reset_copies(np.array([True, False]))
    assert core.steps.tolist() == [0, 3] and not core.done[0] and core.done[1]
    assert (obs[1] == again.obs[1]).all()


def test_bad_actions_are_refused() -> None:
    core = BatchedTag(2, PACK.params())
    core.reset(seed=0)
    with pytest.raises(TagCoreError, match=r"shape \(2, 2, 5\)"):
        core.step(np.zeros((2, 2, 2)))
    with pytest.raises(TagCoreError, match="NaN"):
        core.step(np.full((2, 2, 5), np.nan))
    discrete = BatchedTag(2, PACK.params({"continuous_actions": False}))
    discrete.reset(seed=0)
    with pytest.raises(TagCoreError, match="0..4"):
        discrete.step(np.full((2, 2), 5))


def test_observation_wrappers_need_padding_first_on_the_core() -> None:
    params = PACK.params()
    core = PACK.make_batched_env(params, 2)
    own = core.observation_spaces  # type: ignore[attr-defined]
    args = (core.observation_space, core.action_space, own)
    assert batched_unsupported(parse_wrappers("clip_actions_v0,clip_reward_v0"), *args) == []
    (reason,) = batched_unsupported(parse_wrappers("frame_stack_v1:stack_size=2"), *args)
    assert "different lengths" in reason and "pad_observations_v0" in reason
    specs = parse_wrappers("pad_observations_v0,frame_stack_v1:stack_size=2")
    assert batched_unsupported(specs, *args) == []
    wrapped = wrapped_core(PACK, params, 2, specs)
    assert wrapped is not None and wrapped.observation_space.shape == (16,)
    assert not hasattr(wrapped, "observation_spaces")
    kept = wrapped_core(PACK, params, 2, parse_wrappers("clip_actions_v0"))
    assert kept is not None and kept.observation_spaces == own  # type: ignore[attr-defined]
