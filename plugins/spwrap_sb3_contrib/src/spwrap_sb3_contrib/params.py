"""The parameter models of ``algo=tqc`` and ``algo=trpo`` (their ``algo.*`` keys), apart from
their registration (:mod:`spwrap_sb3_contrib.plugin`) and the learners that use them
(:mod:`spwrap_sb3_contrib.learners`). Light: no torch, no sb3-contrib.
"""

from __future__ import annotations

from pydantic import Field

from spwrap.builtin.sb3_params import Activation
from spwrap.params import PluginParams


class TQCParams(PluginParams):
    """TQC hyperparameters; defaults are sb3-contrib's (SAC's, plus the quantile critics)."""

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
    top_quantiles_to_drop_per_net: int = Field(
        2, ge=0, description="quantiles of each critic dropped from the target (overestimation)"
    )
    n_quantiles: int = Field(25, ge=1, description="quantiles per critic network")
    n_critics: int = Field(2, ge=1, description="critic networks")
    net_arch: list[int] = Field(
        default_factory=lambda: [256, 256],
        description="hidden layer sizes of the actor and critic MLPs",
    )
    activation: Activation = Field("relu", description="hidden activation: tanh, relu or elu")
    device: str = Field("cpu", description="torch device of the learner")


class TRPOParams(PluginParams):
    """TRPO hyperparameters; defaults are sb3-contrib's, the rollout as PPO's."""

    learning_rate: float = Field(1e-3, gt=0, description="Adam step size of the value function")
    n_steps: int | None = Field(
        None,
        ge=1,
        description="rollout length per slot; null "
        "(default): 2048, shrunk to fit steps_per_round / save_every",
    )
    batch_size: int = Field(
        128, ge=1, description="minibatch size of the critic (capped at the rollout)"
    )
    gamma: float = Field(0.99, gt=0, le=1, description="discount factor")
    gae_lambda: float = Field(0.95, gt=0, le=1, description="GAE bias/variance trade-off")
    target_kl: float = Field(0.01, gt=0, description="KL trust region of each policy step")
    cg_max_steps: int = Field(15, ge=1, description="conjugate gradient iterations")
    cg_damping: float = Field(0.1, ge=0, description="damping of the Hessian-vector product")
    line_search_shrinking_factor: float = Field(
        0.8, gt=0, lt=1, description="step shrink per line search iteration"
    )
    line_search_max_iter: int = Field(10, ge=1, description="line search iterations")
    n_critic_updates: int = Field(10, ge=1, description="critic passes over each rollout")
    net_arch: list[int] = Field(
        default_factory=lambda: [64, 64],
        description="hidden layer sizes of the policy and value MLPs",
    )
    activation: Activation = Field("tanh", description="hidden activation: tanh, relu or elu")
    device: str = Field("cpu", description="torch device of the learner")
