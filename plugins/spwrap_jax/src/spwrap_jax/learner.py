"""The ``ppo_jax`` learner: rollouts on spwrap's own VecEnv with a numpy forward pass, the
update of each rollout as one jitted JAX call (:mod:`spwrap_jax.ppo`), export as an ordinary
``spwrap.mlp/1`` version, and its whole state saved and put back without pickle.

:class:`JaxPPOLearner` is a :class:`~spwrap.plugins.backend.Learner` over any VecEnv the trainer
gives a learner (``SelfPlayVecEnv``, the batched core's, in their wrappers): it only calls
``reset`` and ``step``, so every env pack, sampler, opponent and wrapper works unchanged.
It collects rollouts as SB3's ``OnPolicyAlgorithm.collect_rollouts`` does (the unclipped
action stored, the clipped one stepped; ``gamma * V(terminal_observation)`` added to the
reward of an episode cut by its time limit; ``callbacks.on_step`` after every vec step) and
normalises as SB3's ``VecNormalize`` would (:mod:`spwrap.policies.normalize`), with
``algo.normalize_obs`` / ``algo.normalize_reward``.

The random sources are one JAX key (split per rollout into the rollout's action noise,
drawn at once, and the update's shuffles), seeded from :meth:`~JaxPPOLearner.begin_phase`'s
seed; with XLA's threads fixed (:mod:`spwrap_jax.xla`) a learner in the same state with the
same seed learns the same bits.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from spwrap.builtin.sb3.params import rollout_length
from spwrap.errors import ArchiveError, ConfigError
from spwrap.plugins.backend import LearnCallbacks
from spwrap.policies import FrozenPolicy, make_arch
from spwrap.policies.normalize import ObsNormalization, RewardNormalization
from spwrap_jax import distributions as D
from spwrap_jax import nets
from spwrap_jax.checkpoint import (
    CHECKPOINT_FORMAT,
    bad,
    check_state,
    read_checkpoint,
    write_checkpoint,
)
from spwrap_jax.params import ALGO, PPOJaxParams
from spwrap_jax.ppo import Rollout, UpdateConfig, make_update, optimizer
from spwrap_jax.runtime import jax, jnp

#: tensor prefix of the normalisation state in a checkpoint
NORM = "norm"


def _leaf_name(path: tuple[Any, ...]) -> str:
    """A pytree path as a dotted name (``0.mu.pi.0.weight``)."""
    parts = []
    for p in path:
        for attr in ("key", "name", "idx"):
            if hasattr(p, attr):
                parts.append(str(getattr(p, attr)))
                break
    return ".".join(parts)


class JaxPPOLearner:
    """PPO on ``venv`` with ``params`` (:class:`~spwrap_jax.params.PPOJaxParams`), seeded
    by ``seed``: a :class:`~spwrap.plugins.backend.Learner`.

    Args:
        venv: the team's VecEnv (Box observations; Box or Discrete actions).
        params: the hyperparameters.
        seed: seeds the initial weights and the first key.
        steps_hint: learner steps between two saved versions (an unset ``n_steps`` shrinks
            to fit, :func:`~spwrap.builtin.sb3.params.rollout_length`).
    """

    algo = ALGO

    def __init__(
        self, venv: Any, params: PPOJaxParams, seed: int, steps_hint: int | None = None
    ) -> None:
        obs_space, act_space = venv.observation_space, venv.action_space
        if not isinstance(obs_space, gym.spaces.Box):
            raise ConfigError(f"algo {ALGO!r} needs Box observations, the env gives {obs_space}")
        self.venv, self.params = venv, params
        self.n_envs = int(venv.num_envs)
        self.discrete = isinstance(act_space, gym.spaces.Discrete)
        self.obs_shape = tuple(obs_space.shape)
        self.obs_size = math.prod(self.obs_shape)
        if self.discrete:
            self.act_shape: tuple[int, ...] = ()
            self.n_out = int(act_space.n)
        else:
            self.act_shape = tuple(act_space.shape)
            self.n_out = math.prod(self.act_shape)
            self._low = act_space.low.astype(np.float32).reshape(self.n_out)
            self._high = act_space.high.astype(np.float32).reshape(self.n_out)
        self.n_hidden = len(params.net_arch)
        n_steps = rollout_length(params.n_steps, steps_hint, self.n_envs)
        self.cfg = UpdateConfig(
            n_steps=n_steps,
            n_envs=self.n_envs,
            batch_size=min(params.batch_size, n_steps * self.n_envs),
            n_epochs=params.n_epochs,
            gamma=params.gamma,
            gae_lambda=params.gae_lambda,
            clip_range=params.clip_range,
            ent_coef=params.ent_coef,
            vf_coef=params.vf_coef,
            max_grad_norm=params.max_grad_norm,
            learning_rate=params.learning_rate,
            normalize_advantage=True,  # SB3's PPO default (spwrap's ppo keeps it)
            n_hidden=self.n_hidden,
            activation=params.activation,
            discrete=self.discrete,
        )
        self._update = make_update(self.cfg)
        self._optimizer = optimizer(self.cfg)
        self.key = jax.random.key(seed)
        self._host = nets.init_params(
            np.random.default_rng(seed),
            self.obs_size,
            list(params.net_arch),
            self.n_out,
            not self.discrete,
        )
        self.params_tree = {k: jnp.asarray(v) for k, v in self._host.items()}
        self.opt_state = self._optimizer.init(self.params_tree)
        self.obs_norm = (
            ObsNormalization(self.obs_shape, clip=params.clip_obs) if params.normalize_obs else None
        )
        self.reward_norm = (
            RewardNormalization(self.n_envs, params.gamma, params.clip_reward)
            if params.normalize_reward
            else None
        )
        self.num_timesteps = 0
        self.n_updates = 0
        self._last_obs: np.ndarray | None = None
        self._update_key = self.key
        self._last_starts = np.ones(self.n_envs, np.float32)
        self._metrics: dict[str, float] = {}
        self._logger: Any = None
        self._predict = jax.jit(self._predict_out)

    # --- the Learner protocol -----------------------------------------------------------
    def begin_phase(self, seed: int) -> None:
        """The key from ``seed``; the next :meth:`learn` starts fresh episodes."""
        self.key = jax.random.key(seed)
        self._last_obs = None

    def learn(self, steps: int, callbacks: LearnCallbacks | None = None) -> None:
        """Whole rollouts of ``n_steps`` per slot, each followed by its update, until
        ``steps`` more timesteps are done (as SB3's ``learn`` with
        ``reset_num_timesteps=False``)."""
        cb = callbacks if callbacks is not None else LearnCallbacks()
        end = self.num_timesteps + steps
        if self._last_obs is None:
            self._reset()
        while self.num_timesteps < end:
            t0 = time.perf_counter()
            rollout = self._collect(cb)
            t1 = time.perf_counter()
            self._train(rollout)
            self._record(t1 - t0, time.perf_counter() - t1)
        cb.on_learn_end(self.num_timesteps)

    def export(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Copies of the acting weights (the policy MLP, its head and ``log_std``) and
        their ``spwrap.mlp/1`` architecture, with the observation statistics when
        ``normalize_obs``."""
        tensors = nets.export_tensors(self._host, self.n_hidden)
        dist = "categorical" if self.discrete else "gaussian"
        arch = make_arch(
            self.venv.observation_space,
            self.venv.action_space,
            dist,
            n_hidden=self.n_hidden,
            activation=self.params.activation if self.n_hidden else "identity",
            algo=ALGO,
        )
        if self.obs_norm is not None:
            tensors |= self.obs_norm.freeze().to_tensors()
            arch["obs_norm"] = True
        return tensors, arch

    def frozen(self, seed: int | None = None) -> FrozenPolicy:
        """An immutable copy of the current acting policy, for batched inference."""
        return FrozenPolicy(*self.export(), seed=seed)

    def predict(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic policy's actions for raw observations (one per row), computed
        by JAX: what an exported version plays with ``deterministic=True``."""
        rows = self._observe_frozen(obs)
        out = np.asarray(self._predict(self.params_tree, rows))
        if self.discrete:
            return out.argmax(axis=1)
        return np.clip(out, self._low, self._high).reshape(len(rows), *self.act_shape)

    def _predict_out(self, params: Any, x: Any) -> Any:
        return nets.forward(params, x, self.n_hidden, self.params.activation, jnp)[0]

    def metrics(self) -> dict[str, float]:
        """The statistics of the last update, named as SB3's PPO logs them (``train/...``)."""
        return dict(self._metrics)

    def set_tensorboard(self, folder: str | Path | None) -> None:
        """Log :meth:`metrics` after every update to TensorBoard under ``folder`` (SB3's
        logger, so the keys are ``ppo``'s)."""
        self.close()
        if folder is not None:
            from stable_baselines3.common.logger import configure

            self._logger = configure(str(folder), ["tensorboard"])

    def close(self) -> None:
        if self._logger is not None:
            self._logger.close()
            self._logger = None

    # --- rollouts -----------------------------------------------------------------------
    def _observe(self, obs: Any) -> np.ndarray:
        """Raw VecEnv observations as the network's rows: normalised (the statistics
        updated first, as ``VecNormalize``) and flattened, float32."""
        x = np.asarray(obs, np.float32)
        if self.obs_norm is not None:
            self.obs_norm.update(x)
            x = self.obs_norm.normalize(x)
        return x.reshape(self.n_envs, self.obs_size)

    def _observe_frozen(self, obs: Any) -> np.ndarray:
        """Raw observations (any number of rows) as the network's rows, normalised by the
        current statistics without updating them."""
        x = np.asarray(obs, np.float32).reshape(len(obs), *self.obs_shape)
        if self.obs_norm is not None:
            x = self.obs_norm.normalize(x)
        return x.reshape(len(x), self.obs_size)

    def _forward_np(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The rollout's pass: ``(action outputs, values)`` of rows, in numpy."""
        return nets.forward(self._host, rows, self.n_hidden, self.params.activation, np)

    def _value_np(self, rows: np.ndarray) -> np.ndarray:
        return nets.value(self._host, rows, self.n_hidden, self.params.activation, np)

    def _reset(self) -> None:
        self._last_obs = self._observe(self.venv.reset())
        if self.reward_norm is not None:
            self.reward_norm.reset()
        self._last_starts = np.ones(self.n_envs, np.float32)

    def _collect(self, cb: LearnCallbacks) -> Rollout:
        """One rollout of ``n_steps`` vec steps with the current policy."""
        T, N, cfg = self.cfg.n_steps, self.n_envs, self.cfg
        cb.on_rollout_start()
        self.key, k_noise, self._update_key = jax.random.split(self.key, 3)
        noise = np.asarray(D.draw_noise(k_noise, (T, N, self.n_out), self.discrete))
        p, nh, act = self._host, self.n_hidden, self.params.activation
        obs_buf = np.empty((T, N, self.obs_size), np.float32)
        act_buf = np.empty(
            (T, N) if self.discrete else (T, N, self.n_out),
            np.int32 if self.discrete else np.float32,
        )
        logp_buf = np.empty((T, N), np.float32)
        value_buf = np.empty((T, N), np.float32)
        reward_buf = np.empty((T, N), np.float32)
        start_buf = np.empty((T, N), np.float32)
        obs = self._last_obs
        assert obs is not None
        starts = self._last_starts
        dones = np.zeros(N, bool)
        for t in range(T):
            obs_buf[t] = obs
            start_buf[t] = starts
            out, values = nets.forward(p, obs, nh, act, np)
            if self.discrete:
                actions, logp = D.categorical_sample(out, noise[t], np)
                env_actions = actions
            else:
                actions, logp = D.gaussian_sample(out, p["log_std"], noise[t], np)
                env_actions = np.clip(actions, self._low, self._high).reshape(N, *self.act_shape)
            raw_obs, rewards, dones, infos = self.venv.step(env_actions)
            obs = self._observe(raw_obs)
            if self.reward_norm is not None:
                rewards = self.reward_norm.step(rewards, dones)
            self.num_timesteps += N
            cb.on_step(self.num_timesteps, dones, infos)
            act_buf[t] = actions
            logp_buf[t] = logp
            value_buf[t] = values
            reward_buf[t] = rewards
            cut = [
                i
                for i in np.flatnonzero(dones)
                if infos[i].get("TimeLimit.truncated", False)
                and infos[i].get("terminal_observation") is not None
            ]
            if cut:  # SB3 bootstraps an episode cut by its time limit from its last state
                final = self._observe_frozen(
                    np.stack([infos[i]["terminal_observation"] for i in cut])
                )
                reward_buf[t, cut] += cfg.gamma * self._value_np(final)
            starts = dones.astype(np.float32)
        self._last_obs, self._last_starts = obs, starts
        last_values = self._value_np(obs)
        return Rollout(
            obs_buf,
            act_buf,
            logp_buf,
            value_buf,
            reward_buf,
            start_buf,
            last_values.astype(np.float32),
            dones.astype(np.float32),
        )

    # --- updates ------------------------------------------------------------------------
    def _train(self, rollout: Rollout) -> None:
        self.params_tree, self.opt_state, stats = self._update(
            self.params_tree, self.opt_state, self._update_key, rollout
        )
        self._host = nets.to_numpy(self.params_tree)
        self.n_updates += self.cfg.n_epochs
        self._metrics = {f"train/{k}": float(v) for k, v in stats.items()}

    def _record(self, collect_s: float, update_s: float) -> None:
        m = self._metrics
        m["train/n_updates"] = float(self.n_updates)
        m["train/clip_range"] = float(self.cfg.clip_range)
        m["train/learning_rate"] = float(self.cfg.learning_rate)
        if not self.discrete:
            m["train/std"] = float(np.exp(self._host["log_std"]).mean())
        m["time/collect_seconds"] = collect_s
        m["time/update_seconds"] = update_s
        m["time/total_timesteps"] = float(self.num_timesteps)
        if self._logger is not None:
            for k, v in m.items():
                self._logger.record(k, v)
            self._logger.dump(self.num_timesteps)

    # --- state (no pickle: safetensors + JSON) ------------------------------------------
    def _opt_leaves(self) -> list[tuple[str, Any]]:
        leaves, _ = jax.tree_util.tree_flatten_with_path(self.opt_state)
        return [(f"opt.{_leaf_name(path)}", leaf) for path, leaf in leaves]

    def state(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """The whole state as arrays and a JSON-able document (see :meth:`save`)."""
        tensors = {f"params.{k}": np.array(v) for k, v in self.params_tree.items()}
        tensors |= {k: np.array(v) for k, v in self._opt_leaves()}
        tensors["rng.key"] = np.array(jax.random.key_data(self.key))
        if self.obs_norm is not None:
            tensors |= {f"{NORM}.{k}": v for k, v in self.obs_norm.state().items()}
        if self.reward_norm is not None:
            tensors |= {f"{NORM}.{k}": v for k, v in self.reward_norm.state().items()}
        doc = {
            "format": CHECKPOINT_FORMAT,
            "algo": ALGO,
            "sizes": {
                "n_steps": self.cfg.n_steps,
                "batch_size": self.cfg.batch_size,
                "n_envs": self.n_envs,
                "obs": self.obs_size,
                "act": self.n_out,
            },
            "counters": {"num_timesteps": self.num_timesteps, "n_updates": self.n_updates},
            "normalize": {"obs": self.obs_norm is not None, "reward": self.reward_norm is not None},
        }
        return tensors, doc

    def save(self, path: str | Path, root: str | Path | None = None) -> dict[str, str]:
        """Write the whole state as ``<stem>.safetensors`` (``params.<name>``, the optimizer's
        Adam moments and count ``opt.<path>``, the key ``rng.key``, the normalisation
        statistics ``norm.*``) and ``<stem>.json`` (format, algo, sizes, counters), each
        atomically; return ``{posix name relative to root: sha256}``."""
        return write_checkpoint(path, root, *self.state())

    def load_state(self, tensors: dict[str, np.ndarray], doc: Any, shown: dict[str, str]) -> None:
        """Put a saved state into this freshly made learner, after checking it fits.

        Raises:
            RunStateError: it does not fit (keys, shapes, dtypes, sizes, types).
        """
        check_state(tensors, doc, self.state(), shown)
        params = {k: jnp.asarray(tensors[f"params.{k}"]) for k in self.params_tree}
        treedef = jax.tree_util.tree_structure(self.opt_state)
        names = [name for name, _ in self._opt_leaves()]
        opt_state = jax.tree_util.tree_unflatten(treedef, [jnp.asarray(tensors[n]) for n in names])
        try:
            obs_norm = (
                ObsNormalization.from_state(_prefixed(tensors, NORM), "obs_rms")
                if self.obs_norm is not None
                else None
            )
            reward_norm = (
                RewardNormalization.from_state(_prefixed(tensors, NORM), "ret_rms")
                if self.reward_norm is not None
                else None
            )
        except ArchiveError as exc:
            raise bad(shown["state"], f"does not fit this run's normalisation ({exc})") from None
        if reward_norm is not None and len(reward_norm.returns) != self.n_envs:
            raise bad(
                shown["state"],
                f"has returns of {len(reward_norm.returns)} slots, not {self.n_envs}",
            )
        self.params_tree, self.opt_state = params, opt_state
        self._host = nets.to_numpy(params)
        self.key = jax.random.wrap_key_data(jnp.asarray(tensors["rng.key"]))
        self.obs_norm, self.reward_norm = obs_norm, reward_norm
        self.num_timesteps = doc["counters"]["num_timesteps"]
        self.n_updates = doc["counters"]["n_updates"]


def _prefixed(tensors: dict[str, np.ndarray], prefix: str) -> dict[str, np.ndarray]:
    return {
        k.removeprefix(f"{prefix}."): v for k, v in tensors.items() if k.startswith(f"{prefix}.")
    }


def make_learner(
    venv: Any, params: PPOJaxParams, seed: int, steps_hint: int | None = None
) -> JaxPPOLearner:
    """A new learner (the plugin's :func:`~spwrap_jax.plugin.make_ppo_jax` checks the
    spaces first)."""
    return JaxPPOLearner(venv, params, seed, steps_hint)


def load_learner(
    path: str | Path,
    venv: Any,
    params: PPOJaxParams,
    seed: int,
    steps_hint: int | None = None,
    hashes: dict[str, str] | None = None,
) -> JaxPPOLearner:
    """The learner :func:`make_learner` makes with these arguments, its state read from
    the checkpoint at ``path``: each file checked against ``hashes`` before it is parsed,
    every array against the learner before it is loaded.

    Raises:
        RunStateError: a file missing, corrupt or not fitting the run's config.
    """
    tensors, doc, shown = read_checkpoint(path, hashes)
    learner = make_learner(venv, params, seed, steps_hint)
    learner.load_state(tensors, doc, shown)
    return learner
