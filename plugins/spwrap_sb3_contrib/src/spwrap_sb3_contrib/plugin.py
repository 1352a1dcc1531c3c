"""The ``spwrap`` entry point: sb3-contrib's TQC and TRPO as spwrap backends.

Registered through ``spwrap_register_backends``, the hook the built-in PPO and SAC use.
This module is light (no torch, no sb3-contrib): the learners are made in
:mod:`spwrap_sb3_contrib.learners`, imported only when a team trains with one of them.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import gymnasium as gym

from spwrap import hookimpl
from spwrap.plugins.backend import BackendSpec
from spwrap_sb3_contrib.params import TQCParams, TRPOParams

if TYPE_CHECKING:
    from stable_baselines3.common.vec_env import VecEnv

    from spwrap.builtin.sb3 import SB3Learner


def make_tqc(
    venv: VecEnv, params: TQCParams, seed: int, team: str = "learner", steps_hint: int | None = None
) -> SB3Learner:
    """A new TQC learner on ``venv``."""
    from spwrap_sb3_contrib import learners

    TQC.check_spaces(venv.action_space, team)
    return learners.make_tqc(venv, params, seed)


def load_tqc(
    path: str | Path,
    venv: VecEnv,
    params: TQCParams,
    seed: int,
    team: str = "learner",
    steps_hint: int | None = None,
    hashes: dict[str, str] | None = None,
) -> SB3Learner:
    """A TQC learner made as :func:`make_tqc` makes it, with the state (replay buffer
    included) saved at ``path``; every file checked against ``hashes`` first, no pickle."""
    from spwrap.builtin.sb3_checkpoint import load_learner

    return load_learner(make_tqc, True, path, venv, params, seed, team, steps_hint, hashes)


def make_trpo(
    venv: VecEnv,
    params: TRPOParams,
    seed: int,
    team: str = "learner",
    steps_hint: int | None = None,
) -> SB3Learner:
    """A new TRPO learner on ``venv``."""
    from spwrap_sb3_contrib import learners

    TRPO.check_spaces(venv.action_space, team)
    return learners.make_trpo(venv, params, seed, steps_hint)


def load_trpo(
    path: str | Path,
    venv: VecEnv,
    params: TRPOParams,
    seed: int,
    team: str = "learner",
    steps_hint: int | None = None,
    hashes: dict[str, str] | None = None,
) -> SB3Learner:
    """A TRPO learner made as :func:`make_trpo` makes it, with the state saved at ``path``;
    every file checked against ``hashes`` first, no pickle."""
    from spwrap.builtin.sb3_checkpoint import load_learner

    return load_learner(make_trpo, False, path, venv, params, seed, team, steps_hint, hashes)


TQC = BackendSpec(
    "tqc",
    make_tqc,
    load_tqc,
    TQCParams,
    doc="sb3-contrib TQC (Box actions)",
    action_spaces=(gym.spaces.Box,),
)
TRPO = BackendSpec("trpo", make_trpo, load_trpo, TRPOParams, doc="sb3-contrib TRPO")


@hookimpl
def spwrap_register_backends() -> list[BackendSpec]:
    return [TQC, TRPO]
