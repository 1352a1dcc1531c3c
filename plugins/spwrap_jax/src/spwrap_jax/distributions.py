"""The two action distributions of ``ppo_jax``, as SB3's PPO has them, in a few lines each:
a diagonal Gaussian with a state-independent ``log_std`` (Box actions) and a categorical
over logits (Discrete actions). Every function takes the array module ``xp`` (``numpy`` in
the rollout, ``jax.numpy`` in the update), so both compute the same expressions.

Sampling is reparametrised on noise drawn once per rollout (:func:`draw_noise`): a Gaussian
action is ``mean + exp(log_std) * eps`` with ``eps ~ N(0, 1)``; a categorical one is
``argmax(logits + g)`` with ``g ~ Gumbel(0, 1)`` (the Gumbel-max trick), the same laws as
``torch.distributions``' ``Normal.sample`` and ``Categorical.sample``.
"""

from __future__ import annotations

import math
from typing import Any

from spwrap_jax.runtime import jax, jnp

#: ``log(sqrt(2 pi))``, the Gaussian's normalising constant, as torch's ``Normal``.
LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))


def gaussian_log_prob(mean: Any, log_std: Any, actions: Any, xp: Any) -> Any:
    """Log-density of ``actions`` under ``N(mean, exp(log_std)^2)``, summed over the action
    dimensions: ``(n,)``."""
    z = (actions - mean) / xp.exp(log_std)
    return xp.sum(-0.5 * z * z - log_std - LOG_SQRT_2PI, axis=-1)


def gaussian_entropy(log_std: Any, xp: Any) -> Any:
    """The Gaussian's entropy (the same for every row: ``log_std`` is state-independent)."""
    return xp.sum(0.5 + LOG_SQRT_2PI + log_std)


def gaussian_sample(mean: Any, log_std: Any, eps: Any, xp: Any) -> tuple[Any, Any]:
    """``(actions, log_probs)`` of ``mean + exp(log_std) * eps``."""
    actions = mean + xp.exp(log_std) * eps
    return actions, xp.sum(-0.5 * eps * eps - log_std - LOG_SQRT_2PI, axis=-1)


def log_softmax(logits: Any, xp: Any) -> Any:
    """``logits`` normalised to log-probabilities, row by row."""
    shifted = logits - xp.max(logits, axis=-1, keepdims=True)
    return shifted - xp.log(xp.sum(xp.exp(shifted), axis=-1, keepdims=True))


def categorical_log_prob(logits: Any, actions: Any, xp: Any) -> Any:
    """Log-probability of integer ``actions`` (``(n,)``) under ``logits``: ``(n,)``."""
    logp = log_softmax(logits, xp)
    return xp.take_along_axis(logp, actions[:, None].astype(xp.int32), axis=-1)[:, 0]


def categorical_entropy(logits: Any, xp: Any) -> Any:
    """Entropy of each row's categorical: ``(n,)``."""
    logp = log_softmax(logits, xp)
    return -xp.sum(xp.exp(logp) * logp, axis=-1)


def categorical_sample(logits: Any, gumbel: Any, xp: Any) -> tuple[Any, Any]:
    """``(actions, log_probs)`` of ``argmax(logits + gumbel)``."""
    actions = xp.argmax(logits + gumbel, axis=-1)
    logp = log_softmax(logits, xp)
    return actions, xp.take_along_axis(logp, actions[:, None], axis=-1)[:, 0]


def _draw(key: Any, shape: tuple[int, ...], gumbel: bool) -> Any:
    if gumbel:
        return jax.random.gumbel(key, shape, jnp.float32)
    return jax.random.normal(key, shape, jnp.float32)


_draw_jit = jax.jit(_draw, static_argnums=(1, 2))


def draw_noise(key: Any, shape: tuple[int, ...], gumbel: bool) -> Any:
    """A rollout's noise from ``key``: standard normal (Gaussian) or standard Gumbel
    (categorical) float32 of ``shape`` (steps, slots, outputs)."""
    return _draw_jit(key, shape, gumbel)
