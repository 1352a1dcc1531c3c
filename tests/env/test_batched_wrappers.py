"""Batched wrappers give exactly what per-copy SuperSuit gives, on the arena's batched core."""

from __future__ import annotations

import re
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from spwrap.env.batched.apply import (
    BATCHED,
    apply_batched_wrappers,
    batched_unsupported,
    fallback_notice,
)
from spwrap.env.wrappers import WRAPPERS, apply_wrappers, parse_wrappers
from spwrap.errors import ConfigError

arena = pytest.importorskip("spwrap_arena")
from spwrap_arena.batched import BatchedArena  # noqa: E402
from spwrap_arena.env import ArenaEnv  # noqa: E402

B, MAX_CYCLES = 3, 9


def arena_core(n: int, **params: Any) -> Any:
    """A BatchedArena (typed Any: mypy reads the BatchedEnv protocol's spaces as invariant)."""
    return BatchedArena(n, **params)


#: step -> copies reset by hand then (besides those that finished), to stagger the episodes
RESETS = {2: [1], 5: [0, 2], 6: [1]}

SUPPORTED = [
    "frame_stack_v1:stack_size=3",
    "frame_stack_v1:stack_size=2,stack_dim=0",
    "frame_stack_v2:stack_size=3",
    "delay_observations_v0:delay=2",
    "delay_observations_v0:delay=0",
    "max_observation_v0:memory=3",
    "frame_skip_v0:num_frames=3",
    "clip_actions_v0",
    "scale_actions_v0:scale=0.5",
    "clip_reward_v0:lower_bound=-0.05,upper_bound=0.05",
    "normalize_obs_v0:env_min=-1,env_max=1",
    "dtype_v0:dtype=float64",
    "flatten_v0",
    "reshape_v0:shape=[4,6]",
    "pad_observations_v0,pad_action_space_v0",
    "nan_zeros_v0",
    "normalize_obs_v0,frame_stack_v1:stack_size=2,clip_actions_v0,frame_skip_v0:num_frames=2",
    "reshape_v0:shape=[4,6],flatten_v0,frame_stack_v2:stack_size=2,max_observation_v0:memory=2",
]


def both(text: str, n_steps: int = 14, seed: int = 5) -> None:
    """Step the wrapped batched core and B wrapped ArenaEnvs side by side; assert equality."""
    specs = parse_wrappers(text)
    core = apply_batched_wrappers(arena_core(B, randomize=True, max_cycles=MAX_CYCLES), specs)
    envs = [
        apply_wrappers(ArenaEnv(randomize=True, max_cycles=MAX_CYCLES), specs) for _ in range(B)
    ]
    agents = core.agents
    assert core.observation_space == envs[0].observation_space(agents[0])
    assert core.action_space == envs[0].action_space(agents[0])

    def same_obs(batched: np.ndarray, per_copy: list[dict[str, np.ndarray]]) -> None:
        for c in range(B):
            for n, agent in enumerate(agents):
                assert batched[c, n].dtype == per_copy[c][agent].dtype
                np.testing.assert_array_equal(batched[c, n], per_copy[c][agent])

    obs = core.reset(seed=seed)
    same_obs(obs, [e.reset(seed=seed + c)[0] for c, e in enumerate(envs)])
    rng = np.random.default_rng(seed)
    for t in range(n_steps):
        actions = rng.uniform(-1.5, 1.5, size=(B, len(agents), 2)).astype(np.float32)
        if "nan" in text:
            actions[t % B, 0, 1] = np.nan
        obs, rewards, terminated, truncated, winner = core.step(actions)
        per_copy = []
        for c, env in enumerate(envs):
            o, r, term, trunc, info = env.step({a: actions[c, n] for n, a in enumerate(agents)})
            per_copy.append(o)
            assert [r[a] for a in agents] == rewards[c].tolist()
            assert [term[a] for a in agents] == terminated[c].tolist()
            assert [trunc[a] for a in agents] == truncated[c].tolist()
            ended = core.winner_names[int(winner[c])]
            assert info[agents[0]].get("winner") == ended
        same_obs(obs, per_copy)
        mask = (terminated | truncated).all(axis=1)
        mask[RESETS.get(t, [])] = True
        if mask.any():
            obs = core.reset_copies(mask)
            fresh = [envs[c].reset()[0] if mask[c] else per_copy[c] for c in range(B)]
            same_obs(obs, fresh)


@pytest.mark.filterwarnings("ignore:.*NaN action")
@pytest.mark.parametrize("text", SUPPORTED)
def test_batched_equivalent_matches_per_copy_supersuit_exactly(text: str) -> None:
    both(text)


def test_the_comparison_sees_episodes_end_and_restart() -> None:
    core = BatchedArena(B, randomize=True, max_cycles=MAX_CYCLES)
    core.reset(seed=5)
    done = [core.step(np.zeros((B, 2, 2)))[3].all() for _ in range(MAX_CYCLES)]
    assert done[-1] and not any(done[:-1])  # the time limit falls inside the 14 steps


def test_frame_stack_starts_with_zeros_and_shifts() -> None:
    core = apply_batched_wrappers(arena_core(2), parse_wrappers("frame_stack_v1:stack_size=3"))
    first = core.reset(seed=0)
    assert first.shape == (2, 2, 72)
    np.testing.assert_array_equal(first[..., :48], 0.0)
    second = core.step(np.zeros((2, 2, 2)))[0]
    np.testing.assert_array_equal(second[..., 24:48], first[..., 48:])
    np.testing.assert_array_equal(first[..., :48], 0.0)  # earlier results are not changed
    again = core.reset_copies(np.array([True, False]))
    np.testing.assert_array_equal(again[0, :, :48], 0.0)
    np.testing.assert_array_equal(again[1], second[1])


def test_every_batched_name_is_an_allowed_wrapper() -> None:
    assert set(BATCHED) <= set(WRAPPERS)


@pytest.mark.parametrize(
    ("text", "obs_shape", "reason"),
    [
        ("black_death_v3", (24,), "black_death_v3 has no batched equivalent"),
        ("frame_skip_v0:num_frames=[1,3]", (24,), "for an int num_frames only"),
        ("frame_stack_v1", (4, 4, 3), "1-D observations only, not (4, 4, 3)"),
        ("flatten_v0,frame_stack_v1", (4, 4, 3), ""),
        ("reshape_v0:shape=[2,12],frame_stack_v1", (24,), "1-D observations only, not (2, 12)"),
        ("clip_actions_v0", (24,), ""),
        ("", (24,), ""),
    ],
)
def test_batched_unsupported_follows_the_spaces_along_the_list(
    text: str, obs_shape: tuple[int, ...], reason: str
) -> None:
    obs_space = gym.spaces.Box(0.0, 1.0, obs_shape, np.float32)
    act_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    reasons = batched_unsupported(parse_wrappers(text), obs_space, act_space)
    assert (reasons == []) == (reason == "")
    assert all(reason in r for r in reasons)


def test_box_wrappers_on_discrete_actions_are_unsupported_not_crashes() -> None:
    obs_space = gym.spaces.Box(0.0, 1.0, (3,), np.float32)
    reasons = batched_unsupported(
        parse_wrappers("clip_actions_v0"), obs_space, gym.spaces.Discrete(3)
    )
    assert reasons == ["clip_actions_v0 needs Box actions here, got Discrete(3)"]


def test_the_fallback_notice_is_one_line() -> None:
    reasons = batched_unsupported(
        parse_wrappers("black_death_v3,frame_skip_v0:num_frames=[1,2]"),
        gym.spaces.Box(0.0, 1.0, (24,), np.float32),
        gym.spaces.Box(-1.0, 1.0, (2,), np.float32),
    )
    notice = fallback_notice(reasons)
    assert "\n" not in notice and "black_death_v3" in notice and "per-copy envs" in notice


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("black_death_v3", "cannot run on the batched core: black_death_v3 has no batched"),
        ("reshape_v0:shape=[5]", "shape [5] does not hold the 24 values"),
    ],
)
def test_apply_refuses_what_it_cannot_do(text: str, message: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(message)):
        apply_batched_wrappers(arena_core(1), parse_wrappers(text))


def test_normalize_obs_refuses_unbounded_observations() -> None:
    unbounded = gym.spaces.Box(-np.inf, np.inf, (3,), np.float32)
    with pytest.raises(ConfigError, match="infinite bounds"):
        batched_unsupported(parse_wrappers("normalize_obs_v0"), unbounded, unbounded)


class Zeros:
    """A still opponent: the same actions in both views."""

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        return np.zeros((len(obs), 2), np.float32)


def test_batched_self_play_over_wrapped_core_sees_what_per_copy_self_play_sees() -> None:
    from spwrap.env.copies import FixedOpponents
    from spwrap.env.teams import TeamSpec
    from spwrap.env.vec.batched import BatchedSelfPlayVecEnv
    from spwrap.env.vec.selfplay import SelfPlayVecEnv

    specs = parse_wrappers("frame_stack_v1:stack_size=3,clip_actions_v0")
    teams = TeamSpec({"predator": "predator_*", "prey": "prey_*"})
    pool = FixedOpponents({"prey": Zeros()})
    core = apply_batched_wrappers(arena_core(B, randomize=True, max_cycles=4), specs)
    batched = BatchedSelfPlayVecEnv(core, teams, "predator", pool)

    def make() -> Any:
        return apply_wrappers(ArenaEnv(randomize=True, max_cycles=4), specs)

    per_copy = SelfPlayVecEnv([make] * B, teams, "predator", pool)
    for venv in (batched, per_copy):
        venv.seed(3)
    np.testing.assert_array_equal(np.asarray(batched.reset()), np.asarray(per_copy.reset()))
    rng = np.random.default_rng(0)
    for _ in range(10):  # two episode ends
        actions = rng.uniform(-1, 1, size=(B, 2)).astype(np.float32)
        a, b = batched.step(actions), per_copy.step(actions)
        np.testing.assert_array_equal(np.asarray(a[0]), np.asarray(b[0]))
        np.testing.assert_array_equal(a[1], b[1])
        np.testing.assert_array_equal(a[2], b[2])
        for ia, ib in zip(a[3], b[3]):
            if "terminal_observation" in ib:
                np.testing.assert_array_equal(
                    ia["terminal_observation"], ib["terminal_observation"]
                )
