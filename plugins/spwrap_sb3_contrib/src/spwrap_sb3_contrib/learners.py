"""TQC and TRPO models from sb3-contrib, wrapped as spwrap learners.

spwrap's :class:`~spwrap.builtin.sb3.learner.SB3Learner` serves any SB3-style model with an MLP
policy: TRPO's ``ActorCriticPolicy`` exports as PPO's does (a gaussian or categorical head),
TQC's actor as SAC's (a squashed gaussian), and both save and load their full state the
way PPO and SAC do (safetensors and JSON, TQC's replay buffer included, never pickle).
"""

from __future__ import annotations

from sb3_contrib import TQC, TRPO
from stable_baselines3.common.vec_env import VecEnv

from spwrap.builtin.sb3.algos import off_policy_kwargs, rollout_kwargs
from spwrap.builtin.sb3.learner import SB3Learner
from spwrap.builtin.sb3.params import OnPolicyParams
from spwrap_sb3_contrib.params import TQCParams, TRPOParams


def tqc_learner(venv: VecEnv, params: TQCParams, seed: int, steps_hint: int | None) -> SB3Learner:
    """A new TQC model on ``venv`` (MLP actor and quantile critics)."""
    kwargs = off_policy_kwargs(params)
    kwargs["policy_kwargs"] |= {"n_quantiles": params.n_quantiles, "n_critics": params.n_critics}
    model = TQC(
        "MlpPolicy",
        venv,
        top_quantiles_to_drop_per_net=params.top_quantiles_to_drop_per_net,
        seed=seed,
        verbose=0,
        **kwargs,
    )
    return SB3Learner(model, algo="tqc")


def trpo_learner(venv: VecEnv, params: TRPOParams, seed: int, steps_hint: int | None) -> SB3Learner:
    """A new TRPO model on ``venv``; an unset ``n_steps`` shrinks as PPO's does.

    The fields :class:`TRPOParams` adds to the on-policy ones (``target_kl``, ``cg_*``,
    ``line_search_*``, ``n_critic_updates``) are TRPO's arguments of the same names."""
    own = params.model_dump(include=set(TRPOParams.model_fields) - set(OnPolicyParams.model_fields))
    model = TRPO(
        "MlpPolicy", venv, seed=seed, verbose=0, **own, **rollout_kwargs(params, venv, steps_hint)
    )
    return SB3Learner(model, algo="trpo")
