"""``spwrap.testing.check_scripted_bots``: it passes for the toy pack's bot and fails, with a
one-line AssertionError naming the bot, the team and what is wrong, for a broken bot."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from spwrap.builtin.toy import ToyPack, ToyParams
from spwrap.testing import check_scripted_bots


class Bot:
    """A bot that moves right, broken as ``fault`` says."""

    def __init__(self, space: gym.Space, seed: int, fault: str) -> None:
        self.space, self.seed, self.fault = space, seed, fault
        self.rng = np.random.default_rng(seed)

    def act(self, obs: np.ndarray, deterministic: bool = False) -> Any:
        n, fault = len(obs), self.fault
        box = isinstance(self.space, gym.spaces.Box)
        acts = np.full((n, 1) if box else n, 1.0 if box else 2, np.float32 if box else np.int64)
        if not deterministic:  # a random move now and then, from the bot's own generator
            acts[self.rng.random(n) < 0.5] = 0
        if fault == "outside":
            acts[-1] = 5
        elif fault == "shape":
            acts = acts.reshape(n, 1, -1)
        elif fault == "dtype":
            acts = acts.astype(np.float64)
        elif fault == "rows":
            acts = acts[:-1]
        elif fault == "list":
            acts = acts.tolist()
        elif fault == "seeded_quiet" and deterministic:
            acts[:] = self.seed % 2
        elif fault == "unseeded" and not deterministic:  # Box: two such bots never coincide
            acts[:] = np.random.default_rng().uniform(-1.0, 1.0, size=acts.shape)
        return acts


class Silent:
    """Not an Opponent: no ``act``."""


class BrokenPack(ToyPack):
    """The toy pack with one bot, ``"right"``, broken as ``fault`` says."""

    def __init__(self, fault: str = "", roles: dict[str, str] | None = None) -> None:
        self.fault, self.roles = fault, roles or {}

    def scripted_opponents(self, params: ToyParams) -> dict[str, Any]:
        if self.fault == "none":
            return {}
        if self.fault == "foreign":  # the toy pack's own bot, defined in spwrap
            return super().scripted_opponents(params)

        def right(team: str, obs_space: gym.Space, act_space: gym.Space, seed: int) -> Any:
            return Silent() if self.fault == "silent" else Bot(act_space, seed, self.fault)

        return {"right": right}

    def scripted_roles(self, params: ToyParams) -> dict[str, str]:
        return self.roles


def test_the_toy_pack_and_a_working_bot_pass() -> None:
    check_scripted_bots(ToyPack())
    check_scripted_bots(ToyPack(), {"continuous": True, "n_predators": 2, "n_prey": 3})
    for params in ({}, {"continuous": True, "n_prey": 2}):
        check_scripted_bots(BrokenPack(roles={"right": "prey"}), params, seeded_noise=True)


@pytest.mark.parametrize(
    ("fault", "params", "message"),
    [
        ("outside", {}, r"bot 'right' for 'predator' \(deterministic=True\): action 5 of row "),
        ("outside", {"continuous": True}, r"action \[5\.0\] of row 2 not in Box"),
        ("shape", {}, r"actions of shape \(3, 1, 1\), not \(3,\)"),
        ("shape", {"continuous": True}, r"actions of shape \(3, 1, 1\), not \(3, 1\)"),
        ("dtype", {"continuous": True}, "actions of dtype float64 do not cast safely to float32"),
        ("dtype", {}, "actions of dtype float64 do not cast safely to int64"),
        ("rows", {}, "2 actions for 3 rows"),
        ("list", {}, r"\(deterministic=True\): act\(\) returned list"),
        ("silent", {}, "bot 'right' for 'predator': the factory made .*, not an Opponent"),
        ("seeded_quiet", {}, r"deterministic actions depend on the seed \(7 vs 8\)"),
        (
            "unseeded",
            {"continuous": True},
            r"two bots of seed 7 act differently \(deterministic=False, call 1\)",
        ),
        ("none", {}, "env pack 'toy' ships no scripted bot"),
        ("foreign", {}, "bot 'still': its factory is in 'spwrap.builtin.toy', not in package"),
    ],
)
def test_a_broken_bot_fails_with_one_line(fault: str, params: dict, message: str) -> None:
    with pytest.raises(AssertionError, match=message) as err:
        check_scripted_bots(BrokenPack(fault), params)
    assert "\n" not in str(err.value), str(err.value)


def test_seeded_noise_and_the_roles_are_checked() -> None:
    with pytest.raises(AssertionError, match="bots of seeds 7 and 8 act alike"):
        check_scripted_bots(ToyPack(), seeded_noise=True)  # the still bot has no noise
    with pytest.raises(AssertionError, match=r"names 'chase', not a bot of \['right'\]"):
        check_scripted_bots(BrokenPack(roles={"chase": "predator"}))
    with pytest.raises(AssertionError, match="bot 'right' is for 'cat', not a team"):
        check_scripted_bots(BrokenPack(roles={"right": "cat"}))
    check_scripted_bots(BrokenPack("foreign"), package="spwrap")  # bots from another package
