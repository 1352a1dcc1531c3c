"""The mpe_tag scripted bots as references: both roles registered, actions in the space for
any team sizes, obstacles and action type, deterministic per seed, read from observations
only, each beats a random policy, and neither bot wins every episode against the other
(bench/bench_bots.py measures the rates)."""

from __future__ import annotations

import numpy as np
import pytest

from spwrap.errors import ConfigError
from spwrap.testing import check_env_pack, check_scripted_bots
from spwrap.testing.scripted import bot_winners
from spwrap_mpe.bots import MpeBot
from spwrap_mpe.plugin import MpeTagPack

PACK = MpeTagPack()


def test_pack_registers_a_bot_for_each_role_and_passes_the_kit() -> None:
    params = PACK.params({"max_cycles": 50})
    bots = PACK.scripted_opponents(params)
    assert {"pursuit", "evasion"} <= set(bots)
    roles = PACK.scripted_roles(params)
    assert set(roles) == set(bots) and set(roles.values()) == {"predator", "prey"}
    check_env_pack(PACK, params, steps=50, num_cycles=20)


@pytest.mark.parametrize(
    "values",
    [
        {},
        {"n_predators": 2, "n_prey": 3, "num_obstacles": 2},
        {"n_predators": 2, "n_prey": 2, "continuous_actions": False},
    ],
)
def test_bots_pass_the_kit(values: dict) -> None:
    check_scripted_bots(PACK, PACK.params(values))


def test_pursuit_heads_for_the_prey_and_evasion_runs_once_it_is_near() -> None:
    chase = MpeBot("pursuit", "predator", lead=0.0)
    row = np.zeros((2, 8), np.float32)
    row[0, 4:6] = (0.0, -0.5)  # prey below
    row[1, 4:6] = (-0.3, 0.0)  # prey to the left
    np.testing.assert_allclose(chase.act(row, True), [[0, 0, 0, 1, 0], [0, 1, 0, 0, 0]])
    run = MpeBot("evasion", "prey", reaction=0.45)
    row = np.zeros((3, 6), np.float32)
    row[0, 4:6] = (0.3, 0.0)  # predator near on the right: flee left
    row[1, 4:6] = (0.9, 0.0)  # predator far: keep still
    row[2, 2:4], row[2, 4:6] = (-0.95, 0.0), (0.3, 0.0)  # near the left edge: slide along it
    near, far, edge = run.act(row, True)
    assert near[1] == 1.0 and near[2] == 0.0 and not far.any()
    assert edge[1] < 0.5 and max(edge[3], edge[4]) > 0.5
    with pytest.raises(ConfigError, match="6 values"):
        run.act(np.zeros((1, 8)))


def test_pursuit_catches_a_random_prey() -> None:
    params = PACK.params({"max_cycles": 300})
    assert (
        bot_winners(PACK, params, {"predator": "pursuit", "prey": "random"}, range(4))
        == ["predator"] * 4
    )


def test_evasion_outlives_a_random_predator() -> None:
    params = PACK.params({"max_cycles": 300})
    assert (
        bot_winners(PACK, params, {"predator": "random", "prey": "evasion"}, range(4))
        == ["prey"] * 4
    )


def test_pursuit_and_evasion_are_a_fair_match() -> None:
    won = bot_winners(PACK, PACK.params(), {"predator": "pursuit", "prey": "evasion"}, range(8))
    assert 0 < won.count("predator") < 8
