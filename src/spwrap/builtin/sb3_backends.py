"""The built-in backends, Stable-Baselines3 PPO and SAC, registered as a plugin.

This module registers them through ``spwrap_register_backends``, the hook any third-party
backend uses (see ``plugins/spwrap_sb3_contrib`` for one), with their parameter models
(:mod:`spwrap.builtin.sb3_params`, re-exported here). It is light: the SB3 code (:mod:`spwrap.builtin.sb3_algos`, which imports torch, a second's
work) is imported only when a learner is made.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import gymnasium as gym

from spwrap.builtin.sb3_params import PPOParams, SACParams
from spwrap.plugins.backend import BackendSpec
from spwrap.plugins.hookspecs import hookimpl

if TYPE_CHECKING:
    from stable_baselines3.common.vec_env import VecEnv

    from spwrap.builtin.sb3 import SB3Learner


def make_ppo(
    venv: VecEnv, params: PPOParams, seed: int, team: str = "learner", steps_hint: int | None = None
) -> SB3Learner:
    """A new SB3 PPO learner on ``venv``."""
    from spwrap.builtin import sb3_algos

    _spec("ppo").check_spaces(venv.action_space, team)
    return sb3_algos.make_ppo(venv, params, seed, team=team, steps_hint=steps_hint)


def load_ppo(
    path: str | Path,
    venv: VecEnv,
    params: PPOParams,
    seed: int,
    team: str = "learner",
    steps_hint: int | None = None,
    hashes: dict[str, str] | None = None,
) -> SB3Learner:
    """A PPO learner made on ``venv`` as ``make_ppo`` made it, with the state saved at
    ``path`` (no pickle; every file checked against ``hashes`` first)."""
    from spwrap.builtin import sb3_algos

    return sb3_algos.load_ppo(
        path, venv, params, seed, team=team, steps_hint=steps_hint, hashes=hashes
    )


def make_sac(
    venv: VecEnv, params: SACParams, seed: int, team: str = "learner", steps_hint: int | None = None
) -> SB3Learner:
    """A new SB3 SAC learner on ``venv``."""
    from spwrap.builtin import sb3_algos

    _spec("sac").check_spaces(venv.action_space, team)
    return sb3_algos.make_sac(venv, params, seed, team=team, steps_hint=steps_hint)


def load_sac(
    path: str | Path,
    venv: VecEnv,
    params: SACParams,
    seed: int,
    team: str = "learner",
    steps_hint: int | None = None,
    hashes: dict[str, str] | None = None,
) -> SB3Learner:
    """A SAC learner made on ``venv`` as ``make_sac`` made it, with the state saved at
    ``path`` (no pickle; every file checked against ``hashes`` first)."""
    from spwrap.builtin import sb3_algos

    return sb3_algos.load_sac(
        path, venv, params, seed, team=team, steps_hint=steps_hint, hashes=hashes
    )


SB3_BACKENDS = [
    BackendSpec("ppo", make_ppo, load_ppo, PPOParams, doc="Stable-Baselines3 PPO"),
    BackendSpec(
        "sac",
        make_sac,
        load_sac,
        SACParams,
        doc="Stable-Baselines3 SAC (Box actions)",
        action_spaces=(gym.spaces.Box,),
    ),
]


def _spec(name: str) -> BackendSpec:
    return next(b for b in SB3_BACKENDS if b.name == name)


@hookimpl
def spwrap_register_backends() -> list[BackendSpec]:
    return list(SB3_BACKENDS)
