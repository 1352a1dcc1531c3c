"""Env wrappers from the config: the allow-list, validation, the CLI form, the canonical form."""

from __future__ import annotations

import functools
import re
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import supersuit
from pettingzoo import ParallelEnv
from pettingzoo.test import parallel_api_test

from spwrap.builtin.toy import parallel_env as toy_env
from spwrap.env.wrappers import (
    EXCLUDED,
    WRAPPERS,
    WrapperSpec,
    apply_wrappers,
    canonical_json,
    format_signature,
    format_wrappers_cli,
    make_spec,
    parse_wrappers,
    parse_wrappers_cli,
    wrapper_signature,
)
from spwrap.errors import ConfigError

mpe2 = pytest.importorskip("mpe2")
from spwrap_mpe.simple_tag import module_name, simple_tag  # noqa: E402

SIMPLE_TAG = simple_tag()
TAG = module_name()

#: Arguments that fit simple_tag (1 vs 1) for each allowed wrapper, or None for the
#: wrappers whose spaces simple_tag does not have (tested on envs that do, below).
ON_TAG: dict[str, dict[str, Any] | None] = {
    "frame_stack_v1": {"stack_size": 3},
    "frame_stack_v2": {"stack_size": 3},
    "delay_observations_v0": {"delay": 2},
    "max_observation_v0": {"memory": 2},
    "frame_skip_v0": {"num_frames": 2},
    "clip_actions_v0": {},
    "scale_actions_v0": {"scale": 0.5},
    "clip_reward_v0": {"lower_bound": -0.5, "upper_bound": 0.5},
    "normalize_obs_v0": None,  # unbounded observations
    "dtype_v0": {"dtype": "float64"},
    "flatten_v0": {},
    "reshape_v0": None,  # predator and prey observations differ in size
    "color_reduction_v0": None,  # not images
    "resize_v1": None,
    "pad_observations_v0": {},
    "pad_action_space_v0": {},
    "agent_indicator_v0": None,  # observation shapes differ (pad_observations_v0 first)
    "black_death_v3": {},
    "nan_zeros_v0": {},
    "nan_noop_v0": {"no_op_action": [0.0, 0.0, 0.0, 0.0, 0.0]},
}


def tag_env(continuous: bool = True) -> ParallelEnv:
    return SIMPLE_TAG.parallel_env(
        num_good=1, num_adversaries=1, num_obstacles=2, max_cycles=25, continuous_actions=continuous
    )


class ImageEnv(ParallelEnv):
    """Two agents seeing a 4x4 RGB image of random noise; five steps."""

    metadata = {"name": "image_v0"}
    render_mode = None

    def __init__(self) -> None:
        self.possible_agents = ["a_0", "b_0"]
        self.agents: list[str] = []
        self.rng = np.random.default_rng(0)
        self.t = 0

    @functools.cache  # noqa: B019
    def observation_space(self, agent: str) -> gym.Space:
        return gym.spaces.Box(0, 255, (4, 4, 3), np.uint8)

    @functools.cache  # noqa: B019
    def action_space(self, agent: str) -> gym.Space:
        return gym.spaces.Discrete(2)

    def _obs(self) -> dict[str, np.ndarray]:
        return {a: self.rng.integers(0, 256, (4, 4, 3), dtype=np.uint8) for a in self.agents}

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        self.rng = np.random.default_rng(seed)
        self.agents, self.t = list(self.possible_agents), 0
        return self._obs(), {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]):
        self.t += 1
        done = self.t >= 5
        obs = self._obs()
        out: tuple[Any, ...] = (
            obs,
            {a: 0.0 for a in self.agents},
            {a: False for a in self.agents},
            {a: done for a in self.agents},
            {a: {} for a in self.agents},
        )
        if done:
            self.agents = []
        return out


def test_every_public_supersuit_wrapper_is_allowed_or_excluded_with_a_reason() -> None:
    public = {n for n in dir(supersuit) if re.fullmatch(r"[a-z_0-9]+_v\d+", n)}
    assert public == set(WRAPPERS) | set(EXCLUDED)
    assert not set(WRAPPERS) & set(EXCLUDED)
    assert set(ON_TAG) == set(WRAPPERS)


@pytest.mark.parametrize("name", [n for n, a in ON_TAG.items() if a is not None])
def test_allowed_wrapper_passes_the_parallel_api_test_on_simple_tag(name: str) -> None:
    args = ON_TAG[name]
    assert args is not None
    env = apply_wrappers(tag_env(), [make_spec(name, args)])
    parallel_api_test(env, num_cycles=30)


@pytest.mark.parametrize(
    ("text", "env_fn"),
    [
        ("normalize_obs_v0:env_min=-1", toy_env),
        ("pad_observations_v0,reshape_v0:shape=[2,2]", toy_env),
        ("pad_observations_v0,agent_indicator_v0", tag_env),
        ("color_reduction_v0:mode=G", ImageEnv),
        ("resize_v1:x_size=2,y_size=2", ImageEnv),
    ],
)
def test_wrappers_that_need_a_property_work_on_envs_that_have_it(text: str, env_fn: Any) -> None:
    parallel_api_test(apply_wrappers(env_fn(), parse_wrappers(text)), num_cycles=10)


@pytest.mark.parametrize(
    ("name", "needle"),
    [
        ("normalize_obs_v0", "infinite bounds"),
        ("agent_indicator_v0", "pad_observations"),
        ("color_reduction_v0", "3d image"),
    ],
)
def test_a_wrapper_that_does_not_fit_the_env_is_one_line(name: str, needle: str) -> None:
    with pytest.raises(ConfigError, match=f"env wrapper {name} does not fit this env") as info:
        apply_wrappers(tag_env(), [make_spec(name)])
    assert needle in str(info.value) and "\n" not in str(info.value)


def test_box_action_wrappers_refuse_discrete_actions_up_front() -> None:
    with pytest.raises(ConfigError, match="clip_actions_v0 does not fit .* needs Box actions"):
        apply_wrappers(tag_env(continuous=False), parse_wrappers("clip_actions_v0"))


def test_frame_stack_stacks_the_observations_of_simple_tag() -> None:
    env = apply_wrappers(tag_env(), parse_wrappers("frame_stack_v1:stack_size=3"))
    obs, _ = env.reset(seed=0)
    raw, _ = tag_env().reset(seed=0)
    assert env.observation_space("adversary_0").shape == (36,)
    np.testing.assert_array_equal(obs["adversary_0"][:24], 0.0)
    np.testing.assert_array_equal(obs["adversary_0"][24:], raw["adversary_0"])


def test_wrappers_apply_in_order() -> None:
    env = apply_wrappers(
        tag_env(), parse_wrappers("pad_observations_v0,frame_stack_v1:stack_size=2")
    )
    assert env.observation_space("agent_0").shape == (24,)  # padded to 12, then stacked


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("frame_stak_v1", "unknown env wrapper 'frame_stak_v1' (did you mean 'frame_stack_v1'?)"),
        ("observation_lambda_v0", "cannot be used from a config: it takes Python functions"),
        ("sticky_actions_v0", "would not resume bit-exactly"),
        (
            "frame_stack_v1:stak_size=4",
            "frame_stack_v1 has no argument 'stak_size' (did you mean 'stack_size'?); "
            "signature: frame_stack_v1(stack_size=4, stack_dim=-1)",
        ),
        ("dtype_v0", "dtype_v0 needs argument dtype; signature: dtype_v0(dtype)"),
        ("frame_stack_v1:stack_size=four", "stack_size must be an int >= 1, got 'four'"),
        ("frame_stack_v1:stack_size=0", "stack_size must be an int >= 1, got 0"),
        ("dtype_v0:dtype=object", "dtype must be a numpy number dtype name"),
        ("frame_skip_v0:num_frames=[3,1]", "num_frames must be an int >= 1 or [low, high]"),
        (
            "clip_actions_v0:x=1",
            "clip_actions_v0 has no argument 'x'; signature: clip_actions_v0()",
        ),
        ("stack_size=4", "starts with an argument 'stack_size=4'"),
        ("frame_stack_v1:stack_size", "expected ARG=VALUE after frame_stack_v1:"),
        (3, "env.wrappers must be a list"),
        ([{"stack_size": 4}], "an env wrapper needs a name, got None"),
        ([7], "must be a name or a map with a name key"),
        ([{"name": "frame_stack_v1", "stack_size": {"a": 1}}], "must be a plain value"),
        ("clip_reward_v0:upper_bound=.inf", "upper_bound must be a finite number, got inf"),
    ],
)
def test_bad_wrappers_are_one_line_config_errors(value: Any, message: str) -> None:
    with pytest.raises(ConfigError) as info:
        parse_wrappers(value)
    assert message in str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("", []),
        ("clip_actions_v0", [{"name": "clip_actions_v0"}]),
        (
            "frame_stack_v1:stack_size=4,clip_actions_v0",
            [
                {"name": "frame_stack_v1", "stack_size": 4, "stack_dim": -1},
                {"name": "clip_actions_v0"},
            ],
        ),
        (
            "clip_reward_v0:lower_bound=-2,upper_bound=2.5",
            [{"name": "clip_reward_v0", "lower_bound": -2, "upper_bound": 2.5}],
        ),
        ("reshape_v0:shape=[4, 6]", [{"name": "reshape_v0", "shape": [4, 6]}]),
        ("dtype_v0:dtype=float32", [{"name": "dtype_v0", "dtype": "float32"}]),
        (
            "frame_skip_v0:num_frames=[1,3],default_action=0",
            [{"name": "frame_skip_v0", "num_frames": [1, 3], "default_action": 0}],
        ),
        (
            "[{name: frame_stack_v1, stack_size: 2}]",
            [{"name": "frame_stack_v1", "stack_size": 2, "stack_dim": -1}],
        ),
    ],
)
def test_cli_form(text: str, expected: list[dict[str, Any]]) -> None:
    specs = parse_wrappers_cli(text)
    assert [s.as_dict() for s in specs] == expected
    assert parse_wrappers_cli(format_wrappers_cli(specs)) == specs


def test_yaml_list_and_cli_forms_give_the_same_specs() -> None:
    yaml_form = [{"name": "frame_stack_v1", "stack_size": 4}, {"name": "clip_actions_v0"}]
    cli = parse_wrappers("frame_stack_v1:stack_size=4,clip_actions_v0")
    assert parse_wrappers(yaml_form) == cli
    assert parse_wrappers(["frame_stack_v1", "clip_actions_v0"]) == cli  # defaults filled in
    assert parse_wrappers(cli) == cli
    assert parse_wrappers(None) == [] and parse_wrappers([]) == []


def test_canonical_json_is_stable_and_tells_envs_apart() -> None:
    a = parse_wrappers([{"stack_dim": -1, "stack_size": 4, "name": "frame_stack_v1"}])
    b = parse_wrappers("frame_stack_v1")
    assert (
        canonical_json(a)
        == canonical_json(b)
        == ('[{"name":"frame_stack_v1","stack_dim":-1,"stack_size":4}]')
    )
    assert canonical_json([]) == "[]"
    assert hash(a[0]) == hash(b[0]) and len({*a, *b}) == 1
    stack3 = parse_wrappers("frame_stack_v1:stack_size=3")
    assert canonical_json(stack3) != canonical_json(b)
    one = parse_wrappers("pad_observations_v0,flatten_v0")
    other = parse_wrappers("flatten_v0,pad_observations_v0")
    assert canonical_json(one) != canonical_json(other)


def test_spec_arguments_reach_supersuit_as_it_wants_them() -> None:
    spec = make_spec("reshape_v0", {"shape": [12]})
    assert spec.call_args() == {"shape": (12,)}
    assert isinstance(spec, WrapperSpec) and spec.as_dict() == {"name": "reshape_v0", "shape": [12]}


@pytest.mark.parametrize("name", sorted(WRAPPERS))
def test_every_signature_can_be_shown(name: str) -> None:
    assert format_signature(name).startswith(f"{name}(")
    assert "env" not in wrapper_signature(name).parameters


def test_self_play_over_the_wrapped_mpe_tag_pack_sees_stacked_observations() -> None:
    from spwrap.env.copies import FixedOpponents
    from spwrap.env.teams import TeamSpec
    from spwrap.env.vec.selfplay import SelfPlayVecEnv
    from spwrap.policies.frozen import RandomOpponent
    from spwrap_mpe.tag import MpeTagParams, make_tag_env

    specs = parse_wrappers("frame_stack_v1:stack_size=2")
    params = MpeTagParams(max_cycles=5)

    def make() -> ParallelEnv:
        return apply_wrappers(make_tag_env(params), specs)

    prey_space = make().observation_space("agent_0")
    assert prey_space.shape == (2 * make_tag_env(params).observation_space("agent_0").shape[0],)
    bot = RandomOpponent(make().action_space("agent_0"), seed=0)
    venv = SelfPlayVecEnv(
        [make, make],
        TeamSpec({"predator": "adversary_*", "prey": "agent_*"}),
        learner="predator",
        opponents=FixedOpponents({"prey": bot}),
    )
    venv.seed(0)
    first = np.asarray(venv.reset())
    half = first.shape[1] // 2
    np.testing.assert_array_equal(first[:, :half], 0.0)  # nothing before the first frame
    nxt, _, dones, infos = venv.step(np.zeros((2, 5), np.float32))
    nxt = np.asarray(nxt)
    np.testing.assert_array_equal(nxt[:, :half], first[:, half:])  # the frame moved back
    for _ in range(4):
        nxt, _, dones, infos = venv.step(np.zeros((2, 5), np.float32))
    assert dones.all() and infos[0]["terminal_observation"].shape == (2 * half,)
    np.testing.assert_array_equal(
        np.asarray(nxt)[:, :half], 0.0
    )  # a new episode starts a new stack
