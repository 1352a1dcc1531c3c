"""Backends: the adapters to an RL library. Built in: Stable-Baselines3 PPO and SAC.

A backend makes a learner for a :class:`~spwrap.selfplay.SelfPlayVecEnv`; the learner keeps
its optimizer state across rounds, exports frozen policies (weights plus an architecture
description, see :mod:`spwrap.policies`) and saves/loads its full state for ``resume``.
This module holds the registered specs and their parameter models; the SB3 code itself is in
:mod:`spwrap.builtin.sb3`, imported only when a learner is made (torch takes a second to import).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import gymnasium as gym
from pydantic import Field

from spwrap.errors import ConfigError
from spwrap.hookspecs import hookimpl
from spwrap.params import PluginParams

if TYPE_CHECKING:
    from stable_baselines3.common.vec_env import VecEnv

    from spwrap.builtin.sb3 import SB3Learner

Activation = Literal["tanh", "relu", "elu"]


class PPOParams(PluginParams):
    """PPO hyperparameters; defaults are the thesis' (n_epochs 15, gamma 0.95, clip 0.25)."""

    learning_rate: float = Field(3e-4, gt=0, description="Adam step size")
    n_steps: int | None = Field(
        None,
        ge=1,
        description="rollout length per slot; null "
        "(default): 2048, shrunk to fit steps_per_round / save_every",
    )
    batch_size: int = Field(128, ge=1, description="minibatch size (capped at the rollout)")
    n_epochs: int = Field(15, ge=1, description="passes over each rollout")
    gamma: float = Field(0.95, gt=0, le=1, description="discount factor")
    gae_lambda: float = Field(0.95, gt=0, le=1, description="GAE bias/variance trade-off")
    clip_range: float = Field(0.25, gt=0, description="PPO's policy ratio clip")
    ent_coef: float = Field(1e-5, ge=0, description="entropy bonus weight")
    vf_coef: float = Field(0.5, ge=0, description="value loss weight")
    max_grad_norm: float = Field(0.5, gt=0, description="gradient norm clip")
    net_arch: list[int] = Field(
        default_factory=lambda: [64, 64],
        description="hidden layer sizes of the policy and value MLPs",
    )
    activation: Activation = Field("tanh", description="hidden activation: tanh, relu or elu")
    device: str = Field("cpu", description="torch device of the learner")


class SACParams(PluginParams):
    """SAC hyperparameters; defaults are the thesis' (batch 256, gamma 0.99, buffer 1e6)."""

    learning_rate: float = Field(3e-4, gt=0, description="Adam step size")
    buffer_size: int = Field(1_000_000, ge=1, description="replay buffer transitions")
    batch_size: int = Field(256, ge=1, description="minibatch size")
    gamma: float = Field(0.99, gt=0, le=1, description="discount factor")
    tau: float = Field(0.005, gt=0, le=1, description="target network soft update rate")
    learning_starts: int = Field(100, ge=0, description="steps collected before learning")
    train_freq: int = Field(1, ge=1, description="env steps between updates")
    gradient_steps: int = Field(
        1, ge=-1, description="gradient steps per update (-1: as many as env steps)"
    )
    ent_coef: str | float = Field("auto", description="entropy coefficient, or auto (learned)")
    net_arch: list[int] = Field(
        default_factory=lambda: [256, 256],
        description="hidden layer sizes of the actor and critic MLPs",
    )
    activation: Activation = Field("relu", description="hidden activation: tanh, relu or elu")
    device: str = Field("cpu", description="torch device of the learner")


@dataclass(frozen=True)
class BackendSpec:
    """A registered backend: ``algo=<name>`` selects it, ``algo.<param>=...`` sets it."""

    name: str
    #: ``make_learner(venv, params, seed, team=, steps_hint=)`` -> a new learner.
    make_learner: Callable[..., SB3Learner]
    #: ``load_learner(path, venv, params, seed, team=, steps_hint=, hashes=)`` -> the learner
    #: ``make_learner`` made with the same arguments, its state read from the checkpoint
    #: ``path`` (the state file; ``hashes``: run-relative file name -> sha256 of every file of
    #: the checkpoint, as ``learner.save`` returned them). Must never unpickle; a missing,
    #: corrupt or unfitting file raises :class:`~spwrap.errors.RunStateError`.
    load_learner: Callable[..., SB3Learner]
    Params: type[PluginParams]
    doc: str = ""

    def params(self, values: dict[str, Any] | None = None) -> PluginParams:
        return self.Params(**(values or {}))


#: PPO's rollout length per slot when ``n_steps`` is left unset (the thesis').
PPO_N_STEPS = 2048


def ppo_n_steps(n_steps: int | None, steps_hint: int | None, slots: int) -> int:
    """PPO's rollout length per slot: ``n_steps`` if set, else 2048 shrunk so one rollout
    fits ``steps_hint`` (the steps between two saved versions) over ``slots`` env slots.

    ``null`` is what ``config.yaml`` keeps, so a run rebuilt from its own config (resume)
    makes the same choice as the run that wrote it.
    """
    if n_steps is not None:
        return n_steps
    if not steps_hint:
        return PPO_N_STEPS
    return max(8, min(PPO_N_STEPS, steps_hint // slots))


def check_spaces(algo: str, action_space: gym.Space, team: str) -> None:
    """Refuse combinations the algorithm cannot learn, with a one-line reason."""
    if algo == "sac" and not isinstance(action_space, gym.spaces.Box):
        raise ConfigError(
            f"team {team!r}: algo 'sac' needs a continuous (Box) action space, the "
            f"env gives {action_space}; use algo=ppo for this team"
        )
    if not isinstance(action_space, (gym.spaces.Box, gym.spaces.Discrete)):
        raise ConfigError(
            f"team {team!r}: action space {action_space} is not supported; "
            f"spwrap supports Discrete and Box"
        )


def make_ppo(
    venv: VecEnv, params: PPOParams, seed: int, team: str = "learner", steps_hint: int | None = None
) -> SB3Learner:
    """A new SB3 PPO learner on ``venv``."""
    from spwrap.builtin import sb3

    return sb3.make_ppo(venv, params, seed, team=team, steps_hint=steps_hint)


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
    from spwrap.builtin import sb3

    return sb3.load_ppo(path, venv, params, seed, team=team, steps_hint=steps_hint, hashes=hashes)


def make_sac(
    venv: VecEnv, params: SACParams, seed: int, team: str = "learner", steps_hint: int | None = None
) -> SB3Learner:
    """A new SB3 SAC learner on ``venv``."""
    from spwrap.builtin import sb3

    return sb3.make_sac(venv, params, seed, team=team, steps_hint=steps_hint)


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
    from spwrap.builtin import sb3

    return sb3.load_sac(path, venv, params, seed, team=team, steps_hint=steps_hint, hashes=hashes)


BUILTIN_BACKENDS = [
    BackendSpec("ppo", make_ppo, load_ppo, PPOParams, doc="Stable-Baselines3 PPO"),
    BackendSpec("sac", make_sac, load_sac, SACParams, doc="Stable-Baselines3 SAC (Box actions)"),
]


@hookimpl
def spwrap_register_backends() -> list[BackendSpec]:
    return list(BUILTIN_BACKENDS)
