"""The drones' scripted bots as references: both roles registered, actions in the space,
deterministic per seed, each beats a random policy, the knobs are pack parameters the env
never sees, and neither bot wins every episode against the other (bench/bench_bots.py
measures the rates)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from spwrap.envpack import Opponent
from spwrap.policies.frozen import RandomOpponent
from spwrap.testing import check_scripted_bots
from spwrap_drones.bots import DroneBot
from spwrap_drones.plugin import BOT_KEYS, DronesPack

PACK = DronesPack()


def make(name: str, team: str, params: Any, seed: int) -> Opponent:
    """Bot ``name`` (or ``"random"``) made for ``team``."""
    env = PACK.make_env(params)
    try:
        agent = f"{team}_0"
        obs_space, act_space = env.observation_space(agent), env.action_space(agent)
    finally:
        env.close()
    if name == "random":
        return RandomOpponent(act_space, seed=seed)
    return PACK.scripted_opponents(params)[name](team, obs_space, act_space, seed)


def winners(params: Any, predator: str, prey: str, seeds: range) -> list[str | None]:
    """The winner of one episode per seed, each team played by one player on its rows."""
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
        env.close()
        out.append(infos["prey_0"]["winner"])
    return out


def test_pack_registers_a_bot_for_each_role() -> None:
    params = PACK.params()
    bots, roles = PACK.scripted_opponents(params), PACK.scripted_roles(params)
    assert set(roles) == set(bots) and set(roles.values()) == {"predator", "prey"}


@pytest.mark.parametrize("action", ["vel", "rpm"])
def test_bots_pass_the_kit(action: str) -> None:
    params = PACK.params({"randomize": True, "n_predators": 2, "n_prey": 2, "action": action})
    check_scripted_bots(PACK, params, seeded_noise=True)


def test_bot_knobs_are_pack_params_the_env_never_sees() -> None:
    params = PACK.params({"bot_reaction": 3.0, "bot_speed": 0.5, "bot_noise": 0.0})
    env = PACK.make_env(params)
    assert not any(hasattr(env, k) for k in BOT_KEYS)
    env.close()
    bot = make("evasion", "prey", params, 0)
    assert isinstance(bot, DroneBot) and (bot.reaction, bot.speed, bot.noise) == (3.0, 0.5, 0.0)
    row = np.zeros((1, 24), np.float32)
    row[0, 12:15] = (-0.5, 0.0, 0.0)  # the predator 0.75 m behind on -x, both at mid height
    np.testing.assert_allclose(bot.act(row), [[0.5, 0.0, 0.0]], atol=1e-6)
    calm = make("evasion", "prey", PACK.params(), 0)  # reacts within 0.42 m only: hovers
    np.testing.assert_array_equal(calm.act(row, True), [[0.0, 0.0, 0.0]])


def test_pursuit_catches_a_random_prey() -> None:
    params = PACK.params({"randomize": True, "max_cycles": 300})
    assert winners(params, "pursuit", "random", range(4)) == ["predator"] * 4


def test_evasion_outlives_a_random_predator() -> None:
    params = PACK.params({"randomize": True, "max_cycles": 300})
    assert winners(params, "random", "evasion", range(4)) == ["prey"] * 4


@pytest.mark.slow  # 8 episodes of up to 1000 PyBullet steps
def test_pursuit_and_evasion_are_a_fair_match() -> None:
    won = winners(PACK.params({"randomize": True}), "pursuit", "evasion", range(8))
    assert 0 < won.count("predator") < 8
