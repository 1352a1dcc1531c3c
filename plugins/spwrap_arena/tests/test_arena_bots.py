"""The arena's scripted bots as references: both roles registered, actions in the space,
deterministic per seed, each beats a random policy, and (slow) neither bot wins every
episode against the other (bench/bench_bots.py measures the rates)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from spwrap.envpack import Opponent
from spwrap.policies.frozen import RandomOpponent
from spwrap.testing import check_env_pack, check_scripted_bots
from spwrap_arena.plugin import ArenaPack

PACK = ArenaPack()


def make(name: str, team: str, params: Any, seed: int) -> Opponent:
    """Bot ``name`` (or ``"random"``) made for ``team``."""
    env = PACK.make_env(params)
    obs_space, act_space = env.observation_space(f"{team}_0"), env.action_space(f"{team}_0")
    if name == "random":
        return RandomOpponent(act_space, seed=seed)
    return PACK.scripted_opponents(params)[name](team, obs_space, act_space, seed)


def winners(params: Any, predator: str, prey: str, seeds: range) -> list[str | None]:
    """The winner of one episode per seed, each team played by one bot acting on its rows."""
    out = []
    for seed in seeds:
        env = PACK.make_env(params)
        teams = PACK.team_spec(params).resolve(env.possible_agents)
        players = {"predator": make(predator, "predator", params, seed)}
        players["prey"] = make(prey, "prey", params, seed)
        obs, infos = env.reset(seed=seed)
        while env.agents:
            actions = {}
            for team, agents in teams.items():
                acts = players[team].act(np.stack([obs[a] for a in agents]), True)
                actions.update(zip(agents, acts, strict=True))
            obs, _, _, _, infos = env.step(actions)
        out.append(infos["prey_0"]["winner"])
    return out


def test_pack_registers_a_bot_for_each_role_and_passes_the_kit() -> None:
    params = PACK.params({"n_predators": 2, "randomize": True, "max_cycles": 50})
    bots = PACK.scripted_opponents(params)
    assert {"pursuit", "evasion"} <= set(bots)
    roles = PACK.scripted_roles(params)
    assert set(roles) == set(bots) and set(roles.values()) == {"predator", "prey"}
    check_env_pack(PACK, params, steps=50, num_cycles=20)


def test_bots_pass_the_kit() -> None:
    params = PACK.params({"randomize": True, "n_predators": 2, "n_prey": 2})
    check_scripted_bots(PACK, params, resets=4, seeded_noise=True)


def test_bot_knobs_are_pack_params_the_env_never_sees() -> None:
    params = PACK.params({"bot_reaction": 2000.0, "bot_speed": 0.5, "bot_noise": 0.0})
    assert not hasattr(PACK.make_env(params).params, "bot_reaction")
    bot = make("evasion", "prey", params, 0)
    assert (bot.reaction, bot.speed, bot.noise) == (2000.0, 0.5, 0.0)
    row = np.zeros((1, 24), np.float32)
    row[0, 12], row[0, 16] = 1.0, 0.2  # the predator behind, about 850 mm away
    np.testing.assert_allclose(np.abs(bot.act(row)).max(), 0.5)  # runs at half speed
    calm = make("evasion", "prey", PACK.params(), 0)
    np.testing.assert_array_equal(calm.act(row, True), [[0.0, 0.0]])  # too far to run


def test_pursuit_catches_a_random_prey() -> None:
    params = PACK.params({"randomize": True, "max_cycles": 300})
    assert winners(params, "pursuit", "random", range(4)) == ["predator"] * 4


def test_evasion_outlives_a_random_predator() -> None:
    params = PACK.params({"randomize": True, "max_cycles": 300})
    assert winners(params, "random", "evasion", range(4)) == ["prey"] * 4


@pytest.mark.slow  # 8 episodes, most of them 1000 steps: 2-5 s
def test_pursuit_and_evasion_are_a_fair_match() -> None:
    won = winners(PACK.params({"randomize": True}), "pursuit", "evasion", range(8))
    assert 0 < won.count("predator") < 8
