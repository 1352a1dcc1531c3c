"""The arena's scripted bots as references: both roles registered, actions in the space,
deterministic per seed, each beats a random policy, and (slow) neither bot wins every
episode against the other (bench/bench_bots.py measures the rates)."""

from __future__ import annotations

import numpy as np
import pytest

from spwrap.testing import check_env_pack, check_scripted_bots
from spwrap.testing.scripted import bot_winners, check_bots_beat_random, make_bot
from spwrap_arena.plugin import ArenaPack

PACK = ArenaPack()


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
    bot = make_bot(PACK, params, "evasion", "prey", 0)
    assert (bot.reaction, bot.speed, bot.noise) == (2000.0, 0.5, 0.0)
    row = np.zeros((1, 24), np.float32)
    row[0, 12], row[0, 16] = 1.0, 0.2  # the predator behind, about 850 mm away
    np.testing.assert_allclose(np.abs(bot.act(row)).max(), 0.5)  # runs at half speed
    calm = make_bot(PACK, PACK.params(), "evasion", "prey", 0)
    np.testing.assert_array_equal(calm.act(row, True), [[0.0, 0.0]])  # too far to run


@pytest.mark.parametrize(("team", "bot"), [("predator", "pursuit"), ("prey", "evasion")])
def test_each_bot_beats_a_random_policy(team: str, bot: str) -> None:
    params = PACK.params({"randomize": True, "max_cycles": 300})
    check_bots_beat_random(PACK, params, {team: bot})


@pytest.mark.slow  # 8 episodes, most of them 1000 steps: 2-5 s
def test_pursuit_and_evasion_are_a_fair_match() -> None:
    won = bot_winners(
        PACK, PACK.params({"randomize": True}), {"predator": "pursuit", "prey": "evasion"}, range(8)
    )
    assert 0 < won.count("predator") < 8
