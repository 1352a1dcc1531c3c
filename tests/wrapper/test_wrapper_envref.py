"""envref: an env_fn becomes the env.module / env.kwargs the pettingzoo pack calls back."""

from __future__ import annotations

from functools import partial

import pytest
from pettingzoo import ParallelEnv

from spwrap.env.envref import EnvRef, env_ref
from spwrap.errors import ConfigError
from spwrap_mpe.simple_tag import module_name, simple_tag
from spwrap_pettingzoo.plugin import resolve_factory

SIMPLE_TAG = simple_tag()  # mpe2 1.2: simple_tag_v4, before: simple_tag_v3
TAG = module_name()


class DuelEnv(ParallelEnv):
    """A ParallelEnv subclass: recorded under its class name."""

    possible_agents = ["a_0", "b_0"]


def parallel_env(**kwargs):
    return SIMPLE_TAG.parallel_env(**kwargs)


@pytest.mark.parametrize(
    ("env_fn", "ref", "target"),
    [
        (
            partial(partial(SIMPLE_TAG.parallel_env, max_cycles=5), num_obstacles=0),
            EnvRef(f"{TAG}:parallel_env", {"max_cycles": 5, "num_obstacles": 0}),
            SIMPLE_TAG.parallel_env,
        ),
        (DuelEnv, EnvRef(f"{__name__}:DuelEnv"), DuelEnv),
        (
            partial(parallel_env, continuous_actions=True),
            EnvRef(f"{__name__}:parallel_env", {"continuous_actions": True}),
            parallel_env,
        ),
    ],
    ids=["nested-partial", "subclass", "own-function"],
)
def test_the_recorded_name_leads_the_pack_back_to_the_same_factory(env_fn, ref, target):
    got = env_ref(env_fn)
    assert got == ref
    assert resolve_factory(got.module) is target
    assert got.config() == {"name": "pettingzoo", "module": ref.module, "kwargs": ref.kwargs}


def test_a_class_that_is_not_a_parallel_env_has_no_reference():
    ref = env_ref(dict)  # trains if it returns a ParallelEnv; a run cannot name it
    assert ref.module == "" and "not a Python function or a ParallelEnv subclass" in ref.unnamed
    with pytest.raises(ConfigError, match="is a class but not a pettingzoo.ParallelEnv"):
        resolve_factory("collections:OrderedDict")
