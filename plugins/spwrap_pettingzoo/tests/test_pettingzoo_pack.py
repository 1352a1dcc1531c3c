"""The pettingzoo pack: any importable ParallelEnv (a module, a class, an env function),
teams by agent-name pattern, and a one-line ConfigError for every bad env.module."""

from __future__ import annotations

import pytest
from pettingzoo.test import parallel_api_test

from spwrap import TeamSpec
from spwrap.errors import ConfigError
from spwrap_mpe.simple_tag import module_name
from spwrap_pettingzoo import parallel_env
from spwrap_pettingzoo.plugin import PettingZooPack

TAG = module_name()  # mpe2 1.2: simple_tag_v4, before: simple_tag_v3
PACK = PettingZooPack()


def test_pettingzoo_pack_wraps_any_parallel_env() -> None:
    params = PACK.params({"module": TAG, "kwargs": {"num_obstacles": 0, "max_cycles": 25}})
    env = PACK.make_env(params)
    assert TeamSpec({"predator": "adversary_*", "prey": "agent_*"}).resolve(env.possible_agents)
    parallel_api_test(PACK.make_env(params), num_cycles=30)
    with pytest.raises(ConfigError, match="teams.<team>=PATTERNS"):
        PACK.team_spec(params)
    for bad, msg in [
        ({"module": ""}, "needs env.module"),
        ({"module": "no_such_module_xyz"}, "cannot be imported"),
        ({"module": "json:nothing"}, "has no 'nothing'"),
        ({"module": "os:system"}, "not an env factory"),
        ({"module": "builtins:eval"}, "not an env factory"),
        ({"module": "json:loads"}, "not an env factory"),
        ({"module": "os:"}, "not a module path"),
        ({"module": "../evil"}, "not a module path"),
        ({"module": "json:a.b"}, "is not a name"),
        ({"module": TAG, "kwargs": {"bogus": 1}}, "rejected"),
    ]:
        with pytest.raises(ConfigError, match=msg):
            PACK.make_env(PACK.params(bad))


def test_pettingzoo_pack_accepts_a_parallel_env_class_and_env_function() -> None:
    env = PACK.make_env(PACK.params({"module": "spwrap.builtin.toy:ToyTag"}))
    assert env.possible_agents
    env = PACK.make_env(
        PACK.params({"module": f"{TAG}:parallel_env", "kwargs": {"num_obstacles": 0}})
    )
    assert "adversary_0" in env.possible_agents


def test_parallel_env_is_the_modules_env_with_its_kwargs() -> None:
    env = parallel_env(TAG, num_obstacles=0, max_cycles=7)
    assert "adversary_0" in env.possible_agents
    assert env.unwrapped.max_cycles == 7
