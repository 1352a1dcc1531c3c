"""The ``spwrap`` entry point: ``ppo_jax``, PPO whose update of one rollout is one jitted
JAX call, as a spwrap backend.

Registered through ``spwrap_register_backends``, the hook the built-in PPO and SAC use. Its
parameters are ``ppo``'s, names and defaults (:class:`PPOJaxParams` is
:class:`~spwrap.builtin.sb3.params.PPOParams`, in :mod:`spwrap_jax.params`), so ``algo=ppo,ppo_jax`` sweeps one
setting. What it needs of the run is in its spec: XLA's threads
(:func:`spwrap_jax.xla.set_threads`) and its rollout's memory (:func:`memory_estimate`).

This module is light: no JAX (a second's import and XLA's start) until a learner is made
(:mod:`spwrap_jax.learner`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from spwrap import hookimpl
from spwrap.builtin.sb3.params import rollout_length
from spwrap.plugins.backend import FLOAT_BYTES, BackendSpec, BufferNeed, LearnerShape
from spwrap_jax import xla
from spwrap_jax.params import ALGO, ROLLOUT_COPIES, ROLLOUT_EXTRA, PPOJaxParams

if TYPE_CHECKING:
    from spwrap_jax.learner import JaxPPOLearner


def memory_estimate(params: PPOJaxParams, shape: LearnerShape) -> BufferNeed:
    """The rollout one learner keeps, in the copies an update holds at once
    (:data:`ROLLOUT_COPIES`): ``n_steps x slots x (obs + act + 6) x 4`` bytes each."""
    n_steps = rollout_length(params.n_steps, shape.steps_hint, shape.slots)
    size = n_steps * shape.slots * (shape.obs + shape.act + ROLLOUT_EXTRA) * FLOAT_BYTES
    size *= ROLLOUT_COPIES
    return BufferNeed("rollout buffer", size, size, ("n_steps",), ("n_envs",))


def make_ppo_jax(
    venv: Any,
    params: PPOJaxParams,
    seed: int,
    team: str = "learner",
    steps_hint: int | None = None,
) -> JaxPPOLearner:
    """A new ``ppo_jax`` learner on ``venv``."""
    PPO_JAX.check_spaces(venv.action_space, team)
    xla.prepare()
    from spwrap_jax import learner

    return learner.make_learner(venv, params, seed, steps_hint)


def load_ppo_jax(
    path: str | Path,
    venv: Any,
    params: PPOJaxParams,
    seed: int,
    team: str = "learner",
    steps_hint: int | None = None,
    hashes: dict[str, str] | None = None,
) -> JaxPPOLearner:
    """A ``ppo_jax`` learner made as :func:`make_ppo_jax` makes it, with the state saved at
    ``path``; every file checked against ``hashes`` first, no pickle."""
    PPO_JAX.check_spaces(venv.action_space, team)
    xla.prepare()
    from spwrap_jax import learner

    return learner.load_learner(path, venv, params, seed, steps_hint, hashes)


PPO_JAX = BackendSpec(
    ALGO,
    make_ppo_jax,
    load_ppo_jax,
    PPOJaxParams,
    doc="PPO in JAX: the update of a rollout as one jitted call (SB3's semantics)",
    memory_estimate=memory_estimate,
    set_threads=xla.set_threads,
)


@hookimpl
def spwrap_register_backends() -> list[BackendSpec]:
    return [PPO_JAX]


__all__ = ["ALGO", "PPO_JAX", "PPOJaxParams", "memory_estimate"]
