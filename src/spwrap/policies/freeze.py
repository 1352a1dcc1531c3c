"""Freeze any SB3 model's MLP policy into the archive's pickle-free format.

The trainer's learners export through :class:`spwrap.builtin.sb3.learner.SB3Learner` (PPO and SAC);
a user's own loop may train with any SB3 algorithm. :func:`freeze_model` reads the acting
network of the policy families whose acting path is a plain MLP and writes it as the
``spwrap.mlp/1`` tensors and architecture that :class:`~spwrap.policies.frozen.FrozenPolicy` runs:

- on-policy actor-critic policies (PPO, A2C; sb3-contrib's TRPO): ``mlp_extractor.policy_net``
  and ``action_net``, a diagonal Gaussian (Box) or a categorical (Discrete);
- SAC (and sb3-contrib's TQC): ``actor.latent_pi``, ``actor.mu`` and ``actor.log_std``, a
  squashed Gaussian;
- TD3 and DDPG: ``actor.mu`` (an MLP ending in tanh), stored as a squashed Gaussian whose
  spread is zero (log std -20): these policies have no noise of their own (SB3 adds
  exploration noise outside the policy), so their versions act deterministically.

A model trained under SB3's ``VecNormalize`` (found anywhere among the
VecEnv wrappers of ``model.get_env()``) acts on normalised observations, so its version
carries the wrapper's observation statistics (``obs_rms`` mean and var, ``epsilon``,
``clip_obs``) as the ``obs_rms.*`` tensors and ``obs_norm`` of the architecture, as a learner
trained with ``algo.normalize_obs=true`` does (:mod:`spwrap.policies.normalize`): the version takes
the raw observations ``VecNormalize`` receives and acts as ``model.predict(
venv.normalize_obs(obs), deterministic=True)``. The statistics are a snapshot taken when the
model is frozen: training on moves the ``VecNormalize``'s statistics, never a version's.
Reward normalisation (``norm_reward``) only changes what the model learns from, not how it
acts, so nothing of it is carried; a ``VecNormalize`` with ``norm_obs=False`` carries
nothing. Refused: ``VecNormalize`` over Dict observations (``norm_obs_keys``), two of them in
one chain, and a wrapper above it that changes the observation space (``VecFrameStack``
over ``VecNormalize``: the model would not see what the statistics normalise). A model with
no env (loaded without ``env=``) is frozen as it is: spwrap cannot see how it was trained.

Anything else (a CNN or custom features extractor, gSDE, a recurrent policy, DQN's Q-network,
an activation other than tanh, ReLU or ELU) raises one :class:`FreezeError`. Every frozen
policy is checked against the model before it is returned: on a batch of observations drawn
from the observation space its deterministic actions must equal ``model.predict(obs,
deterministic=True)`` (on the normalised observations under ``VecNormalize``), so a version
never plays differently from the model it came from.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from spwrap.errors import SpwrapError
from spwrap.policies.frozen import FrozenPolicy, make_arch
from spwrap.policies.normalize import ObsNormalizer

#: The activations a frozen MLP can run (torch class name -> spwrap name).
ACTIVATIONS = {"Tanh": "tanh", "ReLU": "relu", "ELU": "elu"}
#: log std of a deterministic policy stored as a squashed Gaussian (FrozenPolicy's floor).
ZERO_SPREAD_LOG_STD = -20.0
#: Observations the export is checked on.
CHECK_BATCH = 16


class FreezeError(SpwrapError):
    """An SB3 model whose policy spwrap cannot store as a frozen MLP version."""


def _fail(model: Any, why: str) -> FreezeError:
    return FreezeError(
        f"cannot add a version of this {type(model).__name__} model: {why}; spwrap freezes "
        f"MLP policies (policy='MlpPolicy' with tanh, ReLU or ELU activations) of PPO, A2C, "
        f"SAC, TD3 and DDPG (and sb3-contrib's TRPO and TQC) over a Box observation space"
    )


def _numpy(t: Any) -> np.ndarray:
    return np.asarray(t.detach().cpu().numpy(), dtype=np.float32).copy()


def _mlp(model: Any, net: Any, what: str) -> tuple[list[Any], str]:
    """The Linear layers of ``net`` (Linear, activation, Linear, activation, ...) and the
    activation's name; anything else in it is refused."""
    import torch as th

    modules = list(net) if isinstance(net, th.nn.Sequential) else [net]
    layers, acts = [], set()
    expect_linear = True
    for m in modules:
        if isinstance(m, th.nn.Linear) and expect_linear:
            layers.append(m)
        elif not expect_linear and type(m).__name__ in ACTIVATIONS:
            acts.add(ACTIVATIONS[type(m).__name__])
        else:
            raise _fail(model, f"its {what} holds {type(m).__name__}, not an MLP layer")
        expect_linear = not expect_linear
    if len(acts) > 1:
        raise _fail(model, f"its {what} mixes activations {sorted(acts)}")
    return layers, acts.pop() if acts else "identity"


def _hidden_tensors(layers: list[Any]) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for i, layer in enumerate(layers):
        out[f"hidden.{i}.weight"] = _numpy(layer.weight)
        out[f"hidden.{i}.bias"] = _numpy(layer.bias)
    return out


def _check_extractors(model: Any, *owners: Any) -> None:
    from stable_baselines3.common.torch_layers import FlattenExtractor

    for owner in owners:
        for name in ("features_extractor", "pi_features_extractor"):
            fe = getattr(owner, name, None)
            if fe is not None and not isinstance(fe, FlattenExtractor):
                raise _fail(model, f"its {name} is {type(fe).__name__}, not FlattenExtractor")


def _on_policy(model: Any, policy: Any) -> tuple[dict[str, np.ndarray], str, int, str]:
    from stable_baselines3.common.distributions import (
        CategoricalDistribution,
        DiagGaussianDistribution,
    )

    if any(hasattr(policy, n) for n in ("lstm_actor", "lstm_critic")):
        raise _fail(model, "its policy is recurrent")
    _check_extractors(model, policy)
    layers, activation = _mlp(model, policy.mlp_extractor.policy_net, "policy_net")
    tensors = _hidden_tensors(layers)
    head, _ = _mlp(model, policy.action_net, "action_net")
    tensors["head.weight"], tensors["head.bias"] = _numpy(head[0].weight), _numpy(head[0].bias)
    dist = policy.action_dist
    if type(dist) is DiagGaussianDistribution:
        tensors["log_std"] = _numpy(policy.log_std)
        return tensors, "gaussian", len(layers), activation
    if type(dist) is CategoricalDistribution:
        return tensors, "categorical", len(layers), activation
    raise _fail(model, f"its action distribution is {type(dist).__name__}")


def _squashed(model: Any, actor: Any) -> tuple[dict[str, np.ndarray], str, int, str]:
    _check_extractors(model, actor)
    if getattr(actor, "use_sde", False):
        raise _fail(model, "it uses gSDE (use_sde=True)")
    layers, activation = _mlp(model, actor.latent_pi, "actor.latent_pi")
    tensors = _hidden_tensors(layers)
    tensors["head.weight"], tensors["head.bias"] = _numpy(actor.mu.weight), _numpy(actor.mu.bias)
    tensors["log_std_head.weight"] = _numpy(actor.log_std.weight)
    tensors["log_std_head.bias"] = _numpy(actor.log_std.bias)
    return tensors, "squashed_gaussian", len(layers), activation


def _deterministic(model: Any, actor: Any) -> tuple[dict[str, np.ndarray], str, int, str]:
    import torch as th

    _check_extractors(model, actor)
    modules = list(actor.mu)
    if not modules or not isinstance(modules[-1], th.nn.Tanh):
        raise _fail(model, "its actor does not end in tanh")
    layers, activation = _mlp(model, th.nn.Sequential(*modules[:-1]), "actor.mu")
    *hidden, head = layers
    tensors = _hidden_tensors(hidden)
    tensors["head.weight"], tensors["head.bias"] = _numpy(head.weight), _numpy(head.bias)
    n_out = tensors["head.bias"].shape[0]
    n_in = tensors["head.weight"].shape[1]
    tensors["log_std_head.weight"] = np.zeros((n_out, n_in), dtype=np.float32)
    tensors["log_std_head.bias"] = np.full(n_out, ZERO_SPREAD_LOG_STD, dtype=np.float32)
    return tensors, "squashed_gaussian", len(hidden), activation


def freeze_model(model: Any, check: bool = True) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Copies of an SB3 model's acting weights and their architecture description.

    Args:
        model: a Stable-Baselines3 (or sb3-contrib) model with an MLP policy, possibly
            trained under ``VecNormalize``.
        check: compare the frozen policy's deterministic actions with the model's own.

    Returns:
        ``(tensors, arch)`` as :meth:`spwrap.storage.archive.Archive.add` takes them; under
        ``VecNormalize`` (``norm_obs=True``) they include a copy of its observation
        statistics (``obs_rms.*``, ``arch["obs_norm"]``).

    Raises:
        FreezeError: the model's policy is not one spwrap can store (one line saying why).

    Example:
        >>> tensors, arch = freeze_model(A2C("MlpPolicy", venv))  # doctest: +SKIP
    """
    policy = getattr(model, "policy", None)
    obs_space = getattr(model, "observation_space", None)
    act_space = getattr(model, "action_space", None)
    if policy is None or obs_space is None:
        raise _fail(model, "it is not a Stable-Baselines3 model")
    vecnormalize = _vecnormalize(model)
    if not isinstance(obs_space, gym.spaces.Box):
        raise _fail(model, f"its observation space is {obs_space}")
    if not isinstance(act_space, (gym.spaces.Box, gym.spaces.Discrete)):
        raise _fail(model, f"its action space is {act_space}, not Box or Discrete")
    if getattr(model, "use_sde", False):
        raise _fail(model, "it uses gSDE (use_sde=True)")
    actor = getattr(policy, "actor", None)
    if hasattr(policy, "mlp_extractor") and hasattr(policy, "action_net"):
        tensors, dist, n_hidden, activation = _on_policy(model, policy)
    elif actor is not None and all(hasattr(actor, n) for n in ("latent_pi", "mu", "log_std")):
        tensors, dist, n_hidden, activation = _squashed(model, actor)
    elif actor is not None and hasattr(actor, "mu"):
        tensors, dist, n_hidden, activation = _deterministic(model, actor)
    else:
        raise _fail(model, f"its policy {type(policy).__name__} has no actor network")
    arch = make_arch(
        obs_space,
        act_space,
        dist,
        n_hidden=n_hidden,
        activation=activation,
        algo=type(model).__name__.lower(),
    )
    if vecnormalize is not None:  # the version acts on what the model saw
        norm = ObsNormalizer.from_vecnormalize(vecnormalize)  # copies: a snapshot
        if norm.shape != tuple(obs_space.shape):
            raise _fail(
                model,
                f"its VecNormalize's statistics are for observations of shape {norm.shape}, "
                f"the model observes {tuple(obs_space.shape)}",
            )
        tensors |= norm.to_tensors()
        arch["obs_norm"] = True
    if check:
        _check_same_actions(model, tensors, arch, vecnormalize)
    return tensors, arch


def _vecnormalize(model: Any) -> Any:
    """The ``VecNormalize`` (``norm_obs=True``) between the model and its base VecEnv, or
    ``None``: a model under it acts on normalised observations, which its version must
    reproduce. Other wrappers may sit above or below it; one above it must keep the
    observation space (else the model does not see what the statistics normalise)."""
    from stable_baselines3.common.vec_env import VecEnvWrapper, VecNormalize

    env = model.get_env() if hasattr(model, "get_env") else None
    found, above = None, []
    while isinstance(env, VecEnvWrapper):
        if isinstance(env, VecNormalize):
            if found is not None:
                raise _fail(model, "it trains under two VecNormalize wrappers; use one")
            found = env
        elif found is None:
            above.append(env)
        env = env.venv
    if found is None or not found.norm_obs:  # norm_obs=False: nothing to carry
        return None
    if found.norm_obs_keys is not None or not isinstance(found.observation_space, gym.spaces.Box):
        raise _fail(
            model,
            f"it trains under VecNormalize over {type(found.observation_space).__name__} "
            f"observations (norm_obs_keys={found.norm_obs_keys}); a version carries "
            f"VecNormalize statistics of a Box observation space only",
        )
    for wrapper in above:
        if wrapper.observation_space != found.observation_space:
            raise _fail(
                model,
                f"its {type(wrapper).__name__} above VecNormalize changes the observations "
                f"to {wrapper.observation_space}; put VecNormalize above it",
            )
    return found


def _check_same_actions(
    model: Any,
    tensors: dict[str, np.ndarray],
    arch: dict[str, Any],
    vecnormalize: Any = None,
    atol: float = 1e-4,
) -> None:
    space = model.observation_space
    rng = np.random.default_rng(0)
    low = np.where(np.isfinite(space.low), space.low, -10.0)
    high = np.where(np.isfinite(space.high), space.high, 10.0)
    obs = rng.uniform(low, high, size=(CHECK_BATCH, *space.shape)).astype(np.float32)
    seen = obs if vecnormalize is None else vecnormalize.normalize_obs(obs)
    want, _ = model.predict(seen, deterministic=True)
    got = FrozenPolicy(tensors, arch).act(obs, deterministic=True)
    want = np.asarray(want).reshape(got.shape)
    same = (
        np.array_equal(got, want)
        if arch["dist"] == "categorical"
        else np.allclose(got, want, atol=atol)
    )
    if not same:
        raise _fail(model, "its frozen copy acts differently from the model")
