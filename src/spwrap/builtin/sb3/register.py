"""The built-in backends, Stable-Baselines3 PPO and SAC, registered as a plugin.

This module registers them through ``spwrap_register_backends``, the hook any third-party
backend uses (see ``plugins/spwrap_sb3_contrib`` for one), with their parameter models
(:mod:`spwrap.builtin.sb3.params`, re-exported here). It is light: the SB3 code (:mod:`spwrap.builtin.sb3.algos`, which imports torch, a second's
work) is imported only when a learner is made.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, cast

import gymnasium as gym

from spwrap.builtin.sb3.params import PPOParams, SACParams, rollout_length
from spwrap.plugins.backend import (
    FLOAT_BYTES,
    BackendSpec,
    BufferNeed,
    LearnerShape,
    LoadLearner,
    MakeLearner,
)
from spwrap.plugins.hookspecs import hookimpl

if TYPE_CHECKING:
    from stable_baselines3.common.vec_env import VecEnv

    from spwrap.builtin.sb3.learner import SB3Learner

#: ``new_learner(venv, params, seed, steps_hint)`` -> a new :class:`~spwrap.builtin.sb3.learner.SB3Learner`
#: (the SB3 code itself: :func:`spwrap.builtin.sb3.algos.ppo_learner` and its kind).
NewLearner = Callable[[Any, Any, int, "int | None"], "SB3Learner"]


#: SB3's PPO rollout buffer holds 6 floats per slot and step besides observation and action.
ROLLOUT_EXTRA = 6
#: SB3's replay buffer holds rewards, dones and timeouts besides observations and actions.
REPLAY_EXTRA = 3


def sb3_buffer(params: Any, shape: LearnerShape) -> BufferNeed | None:
    """The :attr:`~spwrap.plugins.backend.BackendSpec.memory_estimate` of an SB3-style
    backend (:func:`sb3_backend`): SB3's buffers, known by the parameters that size them.

    - ``buffer_size`` (off-policy): SB3's replay buffer, ``rows x (2 obs + act + 3) x 4``
      bytes, allocated whole (``buffer_size`` rows over the slots) and filled as the run goes
      (at most ``run_steps`` rows);
    - ``n_steps`` (on-policy): SB3's rollout buffer, written in full every rollout,
      ``n_steps x slots x (obs + act + 6) x 4`` bytes, ``n_steps`` shrunk as
      :func:`~spwrap.builtin.sb3.params.rollout_length` does when it is not set.
    """
    fields = type(params).model_fields
    if "buffer_size" in fields:
        per_slot = max(int(params.buffer_size) // shape.slots, 1)
        rows = per_slot * shape.slots
        row = (2 * shape.obs + shape.act + REPLAY_EXTRA) * FLOAT_BYTES
        filled = min(rows, -(-shape.run_steps // shape.slots) * shape.slots)
        return BufferNeed("replay buffer", filled * row, rows * row, ("buffer_size",))
    if "n_steps" in fields:
        n_steps = rollout_length(params.n_steps, shape.steps_hint, shape.slots)
        size = n_steps * shape.slots * (shape.obs + shape.act + ROLLOUT_EXTRA) * FLOAT_BYTES
        return BufferNeed("rollout buffer", size, size, ("n_steps",), ("n_envs",))
    return None


def sb3_backend(
    name: str,
    Params: type[Any],
    learner: Callable[[], NewLearner],
    *,
    off_policy: bool,
    doc: str,
    action_spaces: tuple[type[gym.Space[Any]], ...] = (gym.spaces.Box, gym.spaces.Discrete),
) -> BackendSpec:
    """The :class:`BackendSpec` of an SB3-style algorithm (SB3's own, sb3-contrib's): its
    ``make_learner`` refuses an action space it cannot learn, then calls the learner factory
    that ``learner()`` returns (a function that imports the SB3 code, so that registration
    stays light); its ``load_learner`` rebuilds the learner so and reads back the state that
    :meth:`SB3Learner.save` wrote (:func:`spwrap.builtin.sb3.checkpoint.load_learner`; the
    replay buffer too where ``off_policy``); its memory estimate is SB3's buffers
    (:func:`sb3_buffer`).
    """

    def make_learner(
        venv: VecEnv, params: Any, seed: int, team: str = "learner", steps_hint: int | None = None
    ) -> SB3Learner:
        spec.check_spaces(venv.action_space, team)
        return learner()(venv, params, seed, steps_hint)

    def load_learner(*args: Any, **kwargs: Any) -> SB3Learner:
        # the arguments of LoadLearner, read by the checkpoint's loader (imported here:
        # it needs torch)
        from spwrap.builtin.sb3.checkpoint import load_learner

        return load_learner(make_learner, off_policy, *args, **kwargs)

    make_learner.__doc__ = f"A new {doc} learner on ``venv``."
    load_learner.__doc__ = (
        f"A {doc} learner made on ``venv`` as ``make_learner`` makes it, with the state saved "
        "at ``path`` (no pickle; every file checked against ``hashes`` first)."
    )
    spec = BackendSpec(
        name,
        make_learner,
        load_learner,
        Params,
        doc=doc,
        action_spaces=action_spaces,
        memory_estimate=sb3_buffer,
    )
    return spec


def _ppo() -> NewLearner:
    from spwrap.builtin.sb3.algos import ppo_learner

    return ppo_learner


def _sac() -> NewLearner:
    from spwrap.builtin.sb3.algos import sac_learner

    return sac_learner


PPO = sb3_backend("ppo", PPOParams, _ppo, off_policy=False, doc="Stable-Baselines3 PPO")
SAC = sb3_backend(
    "sac",
    SACParams,
    _sac,
    off_policy=True,
    doc="Stable-Baselines3 SAC (Box actions)",
    action_spaces=(gym.spaces.Box,),
)
SB3_BACKENDS = [PPO, SAC]


#: The built-in backends' factories (the specs' own, typed as making an
#: :class:`~spwrap.builtin.sb3.learner.SB3Learner`), for code that makes a learner itself.
make_ppo = cast("MakeLearner[SB3Learner]", PPO.make_learner)
load_ppo = cast("LoadLearner[SB3Learner]", PPO.load_learner)
make_sac = cast("MakeLearner[SB3Learner]", SAC.make_learner)
load_sac = cast("LoadLearner[SB3Learner]", SAC.load_learner)


@hookimpl
def spwrap_register_backends() -> list[BackendSpec]:
    return list(SB3_BACKENDS)


__all__ = [
    "PPO",
    "SAC",
    "SB3_BACKENDS",
    "PPOParams",
    "SACParams",
    "load_ppo",
    "load_sac",
    "make_ppo",
    "make_sac",
    "sb3_backend",
    "sb3_buffer",
]
