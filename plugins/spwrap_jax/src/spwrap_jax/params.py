"""``ppo_jax``'s name and parameter model: ``ppo``'s parameters, the same names and defaults.

A leaf (no JAX), imported by the registration (:mod:`spwrap_jax.plugin`) and the learner.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from spwrap.builtin.sb3.params import PPOParams

#: The backend's name (``algo=ppo_jax``).
ALGO = "ppo_jax"
#: Floats per slot and step of the rollout besides observation and action (log-prob,
#: value, reward, episode start, advantage, return).
ROLLOUT_EXTRA = 6
#: Copies of the rollout alive during an update: the host's, the device's, the flattened
#: samples and an epoch's shuffle of them.
ROLLOUT_COPIES = 4


class PPOJaxParams(PPOParams):
    """``ppo``'s hyperparameters, the same names and defaults (the thesis': n_epochs 15,
    gamma 0.95, clip 0.25, ...); ``device`` is where JAX computes."""

    device: Literal["cpu"] = Field(
        "cpu", description="where JAX computes: cpu (the lock's jaxlib is the CPU build)"
    )


__all__ = ["ALGO", "ROLLOUT_COPIES", "ROLLOUT_EXTRA", "PPOJaxParams"]
