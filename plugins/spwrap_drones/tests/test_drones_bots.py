"""The drones' scripted bots as references: both roles registered, actions in the space,
deterministic per seed, each beats a random policy, the knobs are pack parameters the env
never sees, and neither bot wins every episode against the other (bench/bench_bots.py
measures the rates)."""

from __future__ import annotations

import numpy as np
import pytest

from spwrap.testing import check_scripted_bots
from spwrap.testing.scripted import bot_winners, check_bots_beat_random, make_bot
from spwrap_drones.bots import DroneBot
from spwrap_drones.plugin import BOT_KEYS, DronesPack

PACK = DronesPack()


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
    bot = make_bot(PACK, params, "evasion", "prey", 0)
    assert isinstance(bot, DroneBot) and (bot.reaction, bot.speed, bot.noise) == (3.0, 0.5, 0.0)
    row = np.zeros((1, 24), np.float32)
    row[0, 12:15] = (-0.5, 0.0, 0.0)  # the predator 0.75 m behind on -x, both at mid height
    np.testing.assert_allclose(bot.act(row), [[0.5, 0.0, 0.0]], atol=1e-6)
    calm = make_bot(PACK, PACK.params(), "evasion", "prey", 0)  # reacts within 0.42 m only: hovers
    np.testing.assert_array_equal(calm.act(row, True), [[0.0, 0.0, 0.0]])


@pytest.mark.parametrize(("team", "bot"), [("predator", "pursuit"), ("prey", "evasion")])
def test_each_bot_beats_a_random_policy(team: str, bot: str) -> None:
    params = PACK.params({"randomize": True, "max_cycles": 300})
    check_bots_beat_random(PACK, params, {team: bot})


@pytest.mark.slow  # 8 episodes of up to 1000 PyBullet steps
def test_pursuit_and_evasion_are_a_fair_match() -> None:
    won = bot_winners(
        PACK, PACK.params({"randomize": True}), {"predator": "pursuit", "prey": "evasion"}, range(8)
    )
    assert 0 < won.count("predator") < 8
