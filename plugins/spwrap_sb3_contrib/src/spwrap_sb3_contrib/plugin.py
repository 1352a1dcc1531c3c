"""The ``spwrap`` entry point: sb3-contrib's TQC and TRPO as spwrap backends.

Registered through ``spwrap_register_backends``, the hook the built-in PPO and SAC use.
This module is light (no torch, no sb3-contrib): the learners are made in
:mod:`spwrap_sb3_contrib.learners`, imported only when a team trains with one of them.
"""

from __future__ import annotations

import gymnasium as gym

from spwrap import hookimpl
from spwrap.builtin.sb3.register import NewLearner, sb3_backend
from spwrap.plugins.backend import BackendSpec
from spwrap_sb3_contrib.params import TQCParams, TRPOParams


def _tqc() -> NewLearner:
    from spwrap_sb3_contrib.learners import tqc_learner

    return tqc_learner


def _trpo() -> NewLearner:
    from spwrap_sb3_contrib.learners import trpo_learner

    return trpo_learner


TQC = sb3_backend(
    "tqc",
    TQCParams,
    _tqc,
    off_policy=True,
    doc="sb3-contrib TQC (Box actions)",
    action_spaces=(gym.spaces.Box,),
)
TRPO = sb3_backend("trpo", TRPOParams, _trpo, off_policy=False, doc="sb3-contrib TRPO")


@hookimpl
def spwrap_register_backends() -> list[BackendSpec]:
    return [TQC, TRPO]
