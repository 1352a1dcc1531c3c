"""The parameter models of ``algo=tqc`` and ``algo=trpo`` (their ``algo.*`` keys), apart from
their registration (:mod:`spwrap_sb3_contrib.plugin`) and the learners that use them
(:mod:`spwrap_sb3_contrib.learners`). Light: no torch, no sb3-contrib.
"""

from __future__ import annotations

from pydantic import Field

from spwrap.builtin.sb3.params import OffPolicyParams, OnPolicyParams


class TQCParams(OffPolicyParams):
    """TQC hyperparameters; defaults are sb3-contrib's (SAC's, plus the quantile critics)."""

    top_quantiles_to_drop_per_net: int = Field(
        2, ge=0, description="quantiles of each critic dropped from the target (overestimation)"
    )
    n_quantiles: int = Field(25, ge=1, description="quantiles per critic network")
    n_critics: int = Field(2, ge=1, description="critic networks")


class TRPOParams(OnPolicyParams):
    """TRPO hyperparameters; defaults are sb3-contrib's, the rollout as PPO's."""

    learning_rate: float = Field(1e-3, gt=0, description="Adam step size of the value function")
    batch_size: int = Field(
        128, ge=1, description="minibatch size of the critic (capped at the rollout)"
    )
    gamma: float = Field(0.99, gt=0, le=1, description="discount factor")
    target_kl: float = Field(0.01, gt=0, description="KL trust region of each policy step")
    cg_max_steps: int = Field(15, ge=1, description="conjugate gradient iterations")
    cg_damping: float = Field(0.1, ge=0, description="damping of the Hessian-vector product")
    line_search_shrinking_factor: float = Field(
        0.8, gt=0, lt=1, description="step shrink per line search iteration"
    )
    line_search_max_iter: int = Field(10, ge=1, description="line search iterations")
    n_critic_updates: int = Field(10, ge=1, description="critic passes over each rollout")
