"""TQC and TRPO models from sb3-contrib, wrapped as spwrap learners.

spwrap's :class:`~spwrap.builtin.sb3.SB3Learner` serves any SB3-style model with an MLP
policy: TRPO's ``ActorCriticPolicy`` exports as PPO's does (a gaussian or categorical head),
TQC's actor as SAC's (a squashed gaussian), and both save and load their full state the
way PPO and SAC do (safetensors and JSON, TQC's replay buffer included, never pickle).
"""

from __future__ import annotations

from sb3_contrib import TQC, TRPO
from stable_baselines3.common.vec_env import VecEnv

from spwrap.builtin.sb3 import SB3Learner, mlp_policy_kwargs
from spwrap.plugins.backend import rollout_length
from spwrap_sb3_contrib.params import TQCParams, TRPOParams


def make_tqc(venv: VecEnv, params: TQCParams, seed: int) -> SB3Learner:
    """A new TQC model on ``venv`` (MLP actor and quantile critics)."""
    kwargs = mlp_policy_kwargs(params.net_arch, params.activation)
    kwargs |= {"n_quantiles": params.n_quantiles, "n_critics": params.n_critics}
    model = TQC(
        "MlpPolicy",
        venv,
        learning_rate=params.learning_rate,
        buffer_size=params.buffer_size,
        batch_size=params.batch_size,
        gamma=params.gamma,
        tau=params.tau,
        learning_starts=params.learning_starts,
        train_freq=params.train_freq,
        gradient_steps=params.gradient_steps,
        ent_coef=params.ent_coef,
        top_quantiles_to_drop_per_net=params.top_quantiles_to_drop_per_net,
        policy_kwargs=kwargs,
        device=params.device,
        seed=seed,
        verbose=0,
    )
    return SB3Learner(model, algo="tqc")


def make_trpo(venv: VecEnv, params: TRPOParams, seed: int, steps_hint: int | None) -> SB3Learner:
    """A new TRPO model on ``venv``; an unset ``n_steps`` shrinks as PPO's does."""
    n_steps = rollout_length(params.n_steps, steps_hint, venv.num_envs)
    model = TRPO(
        "MlpPolicy",
        venv,
        learning_rate=params.learning_rate,
        n_steps=n_steps,
        batch_size=min(params.batch_size, n_steps * venv.num_envs),
        gamma=params.gamma,
        gae_lambda=params.gae_lambda,
        target_kl=params.target_kl,
        cg_max_steps=params.cg_max_steps,
        cg_damping=params.cg_damping,
        line_search_shrinking_factor=params.line_search_shrinking_factor,
        line_search_max_iter=params.line_search_max_iter,
        n_critic_updates=params.n_critic_updates,
        policy_kwargs=mlp_policy_kwargs(params.net_arch, params.activation),
        device=params.device,
        seed=seed,
        verbose=0,
    )
    return SB3Learner(model, algo="trpo")
