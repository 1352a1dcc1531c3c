"""PPO's update of one rollout as one jitted JAX call: GAE, then every epoch over every
minibatch (``lax.scan``), with SB3's semantics.

:func:`make_update` builds, for one :class:`UpdateConfig`, the pure function
``update(params, opt_state, key, rollout) -> (params, opt_state, stats)``, jitted once. It
does what SB3's ``RolloutBuffer.compute_returns_and_advantage`` and ``PPO.train`` do:

- GAE(lambda) over the rollout, the episode starts masking the bootstrap (the rollout's
  rewards already hold SB3's ``gamma * V(terminal_observation)`` of truncated episodes);
  returns = advantages + values;
- the ``steps x slots`` samples flattened slot-major (SB3's ``swap_and_flatten``), shuffled
  anew each epoch (a permutation drawn from ``key``) and cut into minibatches of
  ``batch_size``, the last one smaller when ``batch_size`` does not divide them (as SB3's
  ``RolloutBuffer.get``);
- per minibatch: advantages normalised (mean, unbiased std + 1e-8, when more than one),
  the clipped surrogate, the value loss (MSE to the returns, no value clipping), the
  entropy bonus, ``loss = pg + ent_coef * entropy_loss + vf_coef * value_loss``; gradients
  clipped to ``max_grad_norm`` as ``torch.nn.utils.clip_grad_norm_`` does
  (``max_norm / (norm + 1e-6)``, at most 1), then Adam (optax, ``eps=1e-5``: SB3's);
- the statistics SB3 logs: policy gradient, value and entropy losses, approximate KL,
  clip fraction (per minibatch), the last loss and the explained variance.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any, NamedTuple

from spwrap_jax import distributions as D
from spwrap_jax.nets import forward
from spwrap_jax.runtime import jax, jnp, lax, optax

#: Adam's epsilon in SB3's ``ActorCriticPolicy`` (torch's default is 1e-8).
ADAM_EPS = 1e-5
#: Added to the advantages' std (SB3) and to the gradient norm (torch) before dividing.
ADV_EPS, NORM_EPS = 1e-8, 1e-6
#: The statistics of each minibatch, in the order :func:`make_update` returns them.
MINIBATCH_STATS = (
    "policy_gradient_loss",
    "value_loss",
    "entropy_loss",
    "approx_kl",
    "clip_fraction",
    "loss",
)


class UpdateConfig(NamedTuple):
    """Everything static about an update: the sizes and the hyperparameters (hashable,
    one compiled update per distinct value)."""

    n_steps: int
    n_envs: int
    batch_size: int
    n_epochs: int
    gamma: float
    gae_lambda: float
    clip_range: float
    ent_coef: float
    vf_coef: float
    max_grad_norm: float
    learning_rate: float
    normalize_advantage: bool
    n_hidden: int
    activation: str
    discrete: bool


class Rollout(NamedTuple):
    """One rollout, ``T`` steps x ``N`` slots (float32 unless said).

    Attributes:
        obs: ``(T, N, obs)`` the observations acted on.
        actions: ``(T, N, act)`` the sampled (unclipped) actions, or ``(T, N)`` int32.
        log_probs, values, rewards, episode_starts: ``(T, N)``.
        last_values: ``(N,)`` the value of the observation after the last step.
        last_dones: ``(N,)`` 1 where the last step ended an episode.
    """

    obs: Any
    actions: Any
    log_probs: Any
    values: Any
    rewards: Any
    episode_starts: Any
    last_values: Any
    last_dones: Any


def optimizer(cfg: UpdateConfig) -> Any:
    """The optimizer of the update: Adam as SB3's PPO makes it (its gradients clipped
    before, by :func:`make_update`)."""
    return optax.adam(cfg.learning_rate, b1=0.9, b2=0.999, eps=ADAM_EPS)


def gae(rollout: Rollout, gamma: float, lam: float) -> tuple[Any, Any]:
    """``(advantages, returns)``, ``(T, N)``, as SB3's ``compute_returns_and_advantage``."""
    next_non_terminal = 1.0 - jnp.concatenate(
        [rollout.episode_starts[1:], rollout.last_dones[None]], axis=0
    )
    next_values = jnp.concatenate([rollout.values[1:], rollout.last_values[None]], axis=0)
    deltas = rollout.rewards + gamma * next_values * next_non_terminal - rollout.values

    def back(last: Any, x: tuple[Any, Any]) -> tuple[Any, Any]:
        delta, nnt = x
        last = delta + gamma * lam * nnt * last
        return last, last

    _, adv = lax.scan(
        back, jnp.zeros_like(rollout.last_values), (deltas, next_non_terminal), reverse=True
    )
    return adv, adv + rollout.values


def _losses(params: Any, batch: tuple[Any, ...], cfg: UpdateConfig) -> tuple[Any, Any]:
    obs, actions, old_log_probs, advantages, returns = batch
    out, values = forward(params, obs, cfg.n_hidden, cfg.activation, jnp)
    if cfg.discrete:
        log_prob = D.categorical_log_prob(out, actions, jnp)
        entropy = D.categorical_entropy(out, jnp)
    else:
        log_std = params["log_std"]
        log_prob = D.gaussian_log_prob(out, log_std, actions, jnp)
        entropy = jnp.broadcast_to(D.gaussian_entropy(log_std, jnp), log_prob.shape)
    if cfg.normalize_advantage and advantages.shape[0] > 1:
        advantages = (advantages - advantages.mean()) / (advantages.std(ddof=1) + ADV_EPS)
    log_ratio = log_prob - old_log_probs
    ratio = jnp.exp(log_ratio)
    clip = cfg.clip_range
    pg_loss = -jnp.mean(
        jnp.minimum(advantages * ratio, advantages * jnp.clip(ratio, 1 - clip, 1 + clip))
    )
    value_loss = jnp.mean((returns - values) ** 2)
    entropy_loss = -jnp.mean(entropy)
    loss = pg_loss + cfg.ent_coef * entropy_loss + cfg.vf_coef * value_loss
    approx_kl = jnp.mean(ratio - 1 - log_ratio)
    clip_fraction = jnp.mean((jnp.abs(ratio - 1) > clip).astype(jnp.float32))
    return loss, jnp.stack([pg_loss, value_loss, entropy_loss, approx_kl, clip_fraction, loss])


def clip_grads(grads: Any, max_norm: float) -> Any:
    """``grads`` scaled as ``torch.nn.utils.clip_grad_norm_`` scales them."""
    norm = jnp.sqrt(sum(jnp.sum(g * g) for g in jax.tree_util.tree_leaves(grads)))
    coef = jnp.minimum(max_norm / (norm + NORM_EPS), 1.0)
    return jax.tree_util.tree_map(lambda g: g * coef, grads)


def _train(cfg: UpdateConfig) -> Any:
    """``train(params, opt_state, perms, rollout) -> (params, opt_state, stats)``: the update
    with each epoch's shuffle given (``perms``: ``(n_epochs, steps x slots)`` int32)."""
    opt = optimizer(cfg)
    total = cfg.n_steps * cfg.n_envs
    bs = cfg.batch_size
    n_full, rem = divmod(total, bs)
    grad_fn = jax.value_and_grad(_losses, has_aux=True)

    def sgd_step(carry: tuple[Any, Any], batch: tuple[Any, ...]) -> tuple[tuple[Any, Any], Any]:
        params, opt_state = carry
        (_, stats), grads = grad_fn(params, batch, cfg)
        grads = clip_grads(grads, cfg.max_grad_norm)
        updates, opt_state = opt.update(grads, opt_state, params)
        return (optax.apply_updates(params, updates), opt_state), stats

    def flat(x: Any) -> Any:  # (T, N, ...) -> (N * T, ...), slot-major as SB3
        return jnp.swapaxes(x, 0, 1).reshape(total, *x.shape[2:])

    def train(params: Any, opt_state: Any, perms: Any, rollout: Rollout) -> tuple[Any, Any, Any]:
        advantages, returns = gae(rollout, cfg.gamma, cfg.gae_lambda)
        data = tuple(
            flat(x) for x in (rollout.obs, rollout.actions, rollout.log_probs, advantages, returns)
        )

        def epoch(carry: tuple[Any, Any], perm: Any) -> tuple[tuple[Any, Any], Any]:
            shuffled = tuple(x[perm] for x in data)
            full = tuple(x[: n_full * bs].reshape(n_full, bs, *x.shape[1:]) for x in shuffled)
            carry, stats = lax.scan(sgd_step, carry, full)
            if rem:
                carry, last = sgd_step(carry, tuple(x[n_full * bs :] for x in shuffled))
                stats = jnp.concatenate([stats, last[None]], axis=0)
            return carry, stats

        (params, opt_state), stats = lax.scan(epoch, (params, opt_state), perms)
        stats = stats.reshape(-1, len(MINIBATCH_STATS))
        out = dict(zip(MINIBATCH_STATS, stats.mean(axis=0)))
        out["loss"] = stats[-1, -1]
        values, rets = flat(rollout.values), flat(returns)
        var_y = jnp.var(rets)
        out["explained_variance"] = jnp.where(
            var_y == 0, jnp.nan, 1 - jnp.var(rets - values) / var_y
        )
        return params, opt_state, out

    return train


def permutations(key: Any, n_epochs: int, total: int) -> Any:
    """Each epoch's shuffle of ``total`` samples, drawn from ``key``: ``(n_epochs, total)``."""
    return jax.vmap(lambda k: jax.random.permutation(k, total))(jax.random.split(key, n_epochs))


@lru_cache(maxsize=32)
def make_update(cfg: UpdateConfig) -> Any:
    """The jitted update of one rollout for ``cfg``, ``update(params, opt_state, key,
    rollout) -> (params, opt_state, stats)`` (see the module docstring); stats is a dict of
    float32 scalars: the means of :data:`MINIBATCH_STATS` over every minibatch, ``loss`` the
    last minibatch's, and ``explained_variance``."""
    train = _train(cfg)
    total = cfg.n_steps * cfg.n_envs

    def update(params: Any, opt_state: Any, key: Any, rollout: Rollout) -> tuple[Any, Any, Any]:
        return train(params, opt_state, permutations(key, cfg.n_epochs, total), rollout)

    return jax.jit(update)


@lru_cache(maxsize=8)
def make_ordered_update(cfg: UpdateConfig) -> Any:
    """The same update with the shuffles given, ``update(params, opt_state, perms,
    rollout)``: to replay another implementation's order (the tests replay SB3's)."""
    return jax.jit(_train(cfg))
