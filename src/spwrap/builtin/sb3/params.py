"""The parameter models of the built-in backends, SB3 PPO and SAC (``algo.*`` keys): their
fields, bounds and defaults, apart from registration (:mod:`spwrap.builtin.sb3.register`)
and from the SB3 code that uses them (:mod:`spwrap.builtin.sb3.algos`). Light: no torch.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from spwrap.params import PluginParams
from spwrap.policies.normalize import CLIP_OBS, CLIP_REWARD

Activation = Literal["tanh", "relu", "elu"]

#: An on-policy rollout's length per slot when ``n_steps`` is left unset (the thesis' PPO).
PPO_N_STEPS = 2048


def rollout_length(n_steps: int | None, steps_hint: int | None, slots: int) -> int:
    """An on-policy rollout's length per slot: ``n_steps`` if set, else 2048 shrunk so one
    rollout fits ``steps_hint`` (the steps between two saved versions) over ``slots`` env
    slots.

    ``null`` is what ``config.yaml`` keeps, so a run rebuilt from its own config (resume)
    makes the same choice as the run that wrote it. SB3's rule for PPO (and sb3-contrib's
    TRPO, and ``ppo_jax``, whose parameters are PPO's), used by their learners and by
    :func:`spwrap.builtin.sb3.register.sb3_buffer` to size their rollout buffers.
    """
    if n_steps is not None:
        return n_steps
    if not steps_hint:
        return PPO_N_STEPS
    return max(8, min(PPO_N_STEPS, steps_hint // slots))


class SB3Params(PluginParams):
    """What every SB3-style model with an MLP policy takes (sb3-contrib's too): its device."""

    device: str = Field("cpu", description="torch device of the learner")


class NormalizeParams(PluginParams):
    """The ``VecNormalize`` a learner may learn through (PPO's and SAC's ``algo.normalize_*``)."""

    normalize_obs: bool = Field(
        False,
        description="normalise the learner's observations by running statistics (VecNormalize); "
        "every exported version carries and applies them",
    )
    normalize_reward: bool = Field(
        False, description="scale the learner's rewards by the running std of its returns"
    )
    clip_obs: float = Field(CLIP_OBS, gt=0, description="bound of normalised observations")
    clip_reward: float = Field(CLIP_REWARD, gt=0, description="bound of normalised rewards")


class OnPolicyParams(SB3Params):
    """An on-policy rollout (PPO, TRPO): its length per slot, unset by default (see
    :func:`rollout_length`), and the MLPs of the thesis' PPO; each
    algorithm gives the step size, minibatch and discount their defaults."""

    learning_rate: float
    batch_size: int
    gamma: float

    n_steps: int | None = Field(
        None,
        ge=1,
        description="rollout length per slot; null "
        "(default): 2048, shrunk to fit steps_per_round / save_every",
    )
    gae_lambda: float = Field(0.95, gt=0, le=1, description="GAE bias/variance trade-off")
    net_arch: list[int] = Field(
        default_factory=lambda: [64, 64],
        description="hidden layer sizes of the policy and value MLPs",
    )
    activation: Activation = Field("tanh", description="hidden activation: tanh, relu or elu")


class OffPolicyParams(SB3Params):
    """An off-policy learner with a replay buffer and soft-updated critics (SAC, TQC);
    defaults are SAC's in SB3 (batch 256, gamma 0.99, buffer 1e6)."""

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


class PPOParams(NormalizeParams, OnPolicyParams):
    """PPO hyperparameters; defaults are the thesis' (n_epochs 15, gamma 0.95, clip 0.25)."""

    learning_rate: float = Field(3e-4, gt=0, description="Adam step size")
    batch_size: int = Field(128, ge=1, description="minibatch size (capped at the rollout)")
    n_epochs: int = Field(15, ge=1, description="passes over each rollout")
    gamma: float = Field(0.95, gt=0, le=1, description="discount factor")
    clip_range: float = Field(0.25, gt=0, description="PPO's policy ratio clip")
    ent_coef: float = Field(1e-5, ge=0, description="entropy bonus weight")
    vf_coef: float = Field(0.5, ge=0, description="value loss weight")
    max_grad_norm: float = Field(0.5, gt=0, description="gradient norm clip")


class SACParams(NormalizeParams, OffPolicyParams):
    """SAC hyperparameters; defaults are the thesis' (batch 256, gamma 0.99, buffer 1e6)."""
