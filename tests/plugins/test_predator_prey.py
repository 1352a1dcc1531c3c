"""spwrap.plugins.predator_prey: the base pack, the bot factory and the bots' helpers."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from spwrap.errors import ConfigError
from spwrap.params import PluginParams
from spwrap.plugins.predator_prey import (
    BotFactory,
    PredatorPreyPack,
    bot_knobs,
    check_bot,
    unit_rows,
)


class Bot:
    def __init__(self, mode: str, team: str, size: int = 1, noise: float = 0.0, seed: int = 0):
        check_bot("toy", mode, team)
        self.args = (mode, team, size, noise, seed)

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        return np.zeros((len(obs), 2), dtype=np.float32)


class Params(PluginParams):
    size: int = 3
    bot_noise: float = 0.25
    bot_speed: float = 0.5


class Pack(PredatorPreyPack):
    name = "toy_tag"
    Params = Params
    predators = "hunter_*"

    def bot(self, params: Params, mode: str) -> BotFactory:
        knobs = bot_knobs(params)
        knobs.pop("speed")
        return BotFactory(Bot, mode, size=params.size, **knobs)


def test_bot_knobs_are_the_bot_parameters_without_their_prefix():
    assert bot_knobs(Params(bot_noise=0.5)) == {"noise": 0.5, "speed": 0.5}
    assert bot_knobs(PluginParams()) == {}


def test_check_bot_names_the_bad_value_and_the_accepted_ones():
    check_bot("toy", "evasion", "prey")
    with pytest.raises(
        ConfigError, match=r"^unknown toy bot 'chase'; available: pursuit, evasion$"
    ):
        check_bot("toy", "chase", "prey")
    with pytest.raises(ConfigError, match=r"^toy bots play team 'predator' or 'prey', got 'red'$"):
        check_bot("toy", "pursuit", "red")


def test_the_factory_makes_the_bot_of_its_mode_with_the_seed_and_names_its_function():
    factory = BotFactory(Bot, "pursuit", size=2)
    bot = factory("prey", None, None, 7)
    assert bot.args == ("pursuit", "prey", 2, 0.0, 7)
    assert factory.func is Bot  # the gauntlet's reference hash takes its package from it
    again = pickle.loads(pickle.dumps(factory))  # reaches subprocess workers
    assert again("predator", None, None, 1).args == ("pursuit", "predator", 2, 0.0, 1)


def test_the_pack_has_the_two_bots_their_roles_and_its_team_patterns():
    pack = Pack()
    params = pack.params({"bot_noise": 0.1})
    bots = pack.scripted_opponents(params)
    assert list(bots) == ["pursuit", "evasion"]
    assert bots["evasion"]("predator", None, None, 3).args == ("evasion", "predator", 3, 0.1, 3)
    assert pack.scripted_roles(params) == {"pursuit": "predator", "evasion": "prey"}
    teams = pack.team_spec(params).resolve(["hunter_0", "hunter_1", "prey_0"])
    assert teams == {"predator": ["hunter_0", "hunter_1"], "prey": ["prey_0"]}


def test_unit_rows_have_length_one_and_zero_rows_stay_zero():
    rows = unit_rows(np.array([[3.0, 4.0], [0.0, 0.0], [0.0, -2.0]]))
    assert rows.tolist() == [[0.6, 0.8], [0.0, 0.0], [0.0, -1.0]]
