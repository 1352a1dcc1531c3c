"""Every registered env pack through the plugin test kit (spwrap.testing)."""

from __future__ import annotations

import numpy as np
import pytest

from spwrap.plugins.registry import build_registry
from spwrap.testing import check_env_pack

# Short episodes keep the suite fast; packs not listed run with their defaults.
FAST = {
    "mpe_tag": {"max_cycles": 50},
    "arena": {"max_cycles": 50},
    "drones": {"max_cycles": 50},
    "toy": {"n_prey": 2, "leave": True},
}
NEEDS_SETUP = {"pettingzoo"}  # needs env.module and teams: plugins/spwrap_pettingzoo/tests

PACKS = [n for n in build_registry().env_packs.names() if n not in NEEDS_SETUP]


@pytest.mark.parametrize("name", PACKS)
def test_env_pack_passes_the_kit(registry, name):
    check_env_pack(registry.env_pack(name), FAST.get(name), steps=100, num_cycles=60)


def test_mpe_tag_catch_ends_episode_with_thesis_reward(registry):
    pack = registry.env_pack("mpe_tag")
    env = pack.make_env(pack.params({"max_cycles": 100}))
    env.reset(seed=0)
    world = env.unwrapped.world
    pred, prey = world.agents
    pred.state.p_pos = prey.state.p_pos.copy()  # put the predator on the prey
    _, rewards, terms, truncs, infos = env.step(
        {a: env.action_space(a).sample() * 0 for a in env.agents}
    )
    assert terms == {"adversary_0": True, "agent_0": True}
    assert rewards == {"adversary_0": 10.0, "agent_0": -10.0}
    assert infos["agent_0"]["winner"] == "predator" and env.agents == []
    traj = env.trajectory
    assert traj["agent_0"].shape == (2, 2)
    np.testing.assert_allclose(traj["adversary_0"][-1], world.agents[0].state.p_pos)


def test_mpe_tag_time_limit_gives_prey_the_win(registry):
    pack = registry.env_pack("mpe_tag")
    env = pack.make_env(pack.params({"max_cycles": 3}))
    env.reset(seed=0)
    env.unwrapped.world.agents[0].state.p_pos[:] = [-0.9, -0.9]
    env.unwrapped.world.agents[1].state.p_pos[:] = [0.9, 0.9]
    zero = {a: env.action_space(a).low * 0 for a in env.agents}
    for _ in range(3):
        _, rewards, terms, truncs, infos = env.step(zero)
    assert truncs["agent_0"] and not terms["agent_0"]
    assert rewards == {"adversary_0": -10.0, "agent_0": 10.0}
    assert infos["adversary_0"]["winner"] == "prey"


@pytest.mark.parametrize("n_pred, n_prey, continuous", [(1, 1, True), (3, 2, False)])
def test_mpe_tag_n_vs_m(registry, n_pred, n_prey, continuous):
    pack = registry.env_pack("mpe_tag")
    params = pack.params(
        {
            "n_predators": n_pred,
            "n_prey": n_prey,
            "continuous_actions": continuous,
            "max_cycles": 30,
        }
    )
    env = pack.make_env(params)
    teams = pack.team_spec(params).resolve(env.possible_agents)
    assert len(teams["predator"]) == n_pred and len(teams["prey"]) == n_prey
