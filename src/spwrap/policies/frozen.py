"""Frozen policies: the opponents that play from the archive.

A :class:`FrozenPolicy` is rebuilt from a safetensors file's tensors and its architecture
description (plain JSON in the file's metadata): no pickle, no torch module, no optimizer.
Inference is a few numpy matrix products over a whole batch of agents, so all the agents
that one version plays, across every env copy, cost one call per step.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Mapping, Sequence
from typing import Any, TypeGuard

import gymnasium as gym
import numpy as np

from spwrap.errors import ArchiveError
from spwrap.policies.normalize import OBS_PREFIX, ObsNormalizer

try:  # the ufunc np.clip calls (through Python layers that cost more than a small batch)
    from numpy._core.umath import clip as _clip  # type: ignore[attr-defined]
except ImportError:  # pragma: no cover - another numpy layout
    _clip = np.clip

ARCH_KEY = "spwrap.arch"
ARCH_FORMAT = "spwrap.mlp/1"
DISTS = ("categorical", "gaussian", "squashed_gaussian")
_ACTIVATIONS: dict[str, Callable[[np.ndarray], np.ndarray]] = {
    "tanh": np.tanh,
    "relu": lambda x: np.maximum(x, 0.0),
    "elu": lambda x: np.where(x > 0, x, np.expm1(np.minimum(x, 0.0))),
    "identity": lambda x: x,
}


def _is_int(x: object) -> TypeGuard[int]:
    return isinstance(x, int) and not isinstance(x, bool)


class FrozenPolicy:
    """An immutable MLP policy for batched, no-grad CPU inference.

    Args:
        tensors: ``hidden.{i}.weight``/``hidden.{i}.bias`` for each hidden layer,
            ``head.weight``/``head.bias``, and ``log_std`` (gaussian) or
            ``log_std_head.weight``/``log_std_head.bias`` (squashed gaussian); with
            ``obs_norm`` in the architecture, the observation statistics ``obs_rms.*``
            (:class:`~spwrap.policies.normalize.ObsNormalizer`), applied before the network.
        arch: the architecture description (see :func:`make_arch`).
        seed: seed of the generator used for stochastic actions.
    """

    def __init__(
        self, tensors: Mapping[str, np.ndarray], arch: Mapping[str, Any], seed: int | None = None
    ) -> None:
        if not isinstance(arch, Mapping):
            raise ArchiveError(
                f"policy architecture must be a JSON object, got {type(arch).__name__}"
            )
        vid = arch.get("version")
        where = self._where = (
            f"version {vid}"
            if isinstance(vid, str) and re.fullmatch(r"[\w.-]{1,80}", vid)
            else "policy file"
        )

        def bad(field: str, problem: str) -> ArchiveError:
            return ArchiveError(
                f"{where}: architecture field {field!r} {problem}; the file was "
                f"not written by spwrap or was edited (restore it from a copy)"
            )

        if arch.get("format") != ARCH_FORMAT:
            raise bad("format", f"is {arch.get('format')!r}, expected {ARCH_FORMAT!r}")
        if arch.get("dist") not in DISTS:
            raise bad("dist", f"is {arch.get('dist')!r}; accepted: {', '.join(DISTS)}")
        activation = arch.get("activation", "tanh")
        if not isinstance(activation, str) or activation not in _ACTIVATIONS:
            raise bad("activation", f"is {activation!r}; accepted: {', '.join(_ACTIVATIONS)}")
        n_hidden = arch.get("n_hidden")
        if not _is_int(n_hidden) or not 0 <= n_hidden <= 64:
            raise bad("n_hidden", f"is {n_hidden!r}, expected an integer from 0 to 64")
        obs_shape = arch.get("obs_shape")
        if (
            not isinstance(obs_shape, list)
            or not obs_shape
            or not all(_is_int(d) and d > 0 for d in obs_shape)
        ):
            raise bad("obs_shape", f"is {obs_shape!r}, expected a list of positive integers")
        self.arch = dict(arch)
        self.dist: str = arch["dist"]
        self._act_fn = _ACTIVATIONS[activation]
        self.obs_norm = self._read_obs_norm(tensors, arch, where, obs_shape)
        # Copies: a frozen policy never aliases the learner's live weights.
        try:
            t = {
                k: np.array(v, dtype=np.float32, copy=True)
                for k, v in tensors.items()
                if not k.startswith(f"{OBS_PREFIX}.")
            }
        except (TypeError, ValueError) as exc:
            raise ArchiveError(f"{where}: policy weights are not numeric arrays: {exc}") from None
        try:
            self._hidden = [
                (t[f"hidden.{i}.weight"].T.copy(), t[f"hidden.{i}.bias"]) for i in range(n_hidden)
            ]
            self._head = (t["head.weight"].T.copy(), t["head.bias"])
            if self.dist == "gaussian":
                self._log_std = t["log_std"]
            elif self.dist == "squashed_gaussian":
                self._log_std_head = (t["log_std_head.weight"].T.copy(), t["log_std_head.bias"])
        except KeyError as exc:
            raise ArchiveError(f"{where}: policy weights lack tensor {exc.args[0]!r}") from None
        for name, x in t.items():
            if not np.isfinite(x).all():
                raise ArchiveError(f"{where}: tensor {name!r} holds NaN or infinite values")
        self.obs_shape = tuple(obs_shape)
        width = int(np.prod(self.obs_shape))
        layers = [(f"hidden.{i}", w, b) for i, (w, b) in enumerate(self._hidden)]
        layers.append(("head", *self._head))
        source = f"obs_shape {list(self.obs_shape)}"
        for name, w, b in layers:  # w is (inputs, outputs) here
            if w.ndim != 2 or w.shape[0] != width:
                raise ArchiveError(
                    f"{where}: tensor {name}.weight has shape "
                    f"{tuple(w.T.shape)}, expected (outputs, {width}) to take "
                    f"the {width} inputs of {source}"
                )
            if b.shape != (w.shape[1],):
                raise ArchiveError(
                    f"{where}: tensor {name}.bias has shape {tuple(b.shape)}, "
                    f"expected ({w.shape[1]},) like {name}.weight's outputs"
                )
            width, source = w.shape[1], name
        n_out = self._head[0].shape[1]
        if self.dist == "categorical":
            self.action_shape: tuple[int, ...] = ()
            n_actions = arch.get("n_actions", n_out)
            if not _is_int(n_actions) or n_actions != n_out or n_out < 1:
                raise bad("n_actions", f"is {n_actions!r} but the head has {n_out} outputs")
            self.n_actions: int | None = n_out
        else:
            shape = arch.get("action_shape")
            if not isinstance(shape, list) or not all(_is_int(d) and d > 0 for d in shape):
                raise bad("action_shape", f"is {shape!r}, expected a list of positive integers")
            self.action_shape = tuple(shape)
            self.n_actions = None
            size = int(np.prod(self.action_shape))
            if size != n_out:
                raise bad(
                    "action_shape", f"is {shape!r} ({size} values) but the head has {n_out} outputs"
                )
            for key in ("low", "high"):
                v = arch.get(key)
                if (
                    not isinstance(v, list)
                    or len(v) != size
                    or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
                ):
                    raise bad(
                        key,
                        f"must be a list of {size} numbers (one per action value), "
                        f"got {str(v)[:60]}",
                    )
            self._low = np.asarray(arch["low"], dtype=np.float32).reshape(self.action_shape)
            self._high = np.asarray(arch["high"], dtype=np.float32).reshape(self.action_shape)
            if not (
                np.isfinite(self._low).all()
                and np.isfinite(self._high).all()
                and (self._low <= self._high).all()
            ):
                raise bad("low", "and 'high' must be finite with low <= high")
            if self.dist == "gaussian" and self._log_std.shape != (n_out,):
                raise ArchiveError(
                    f"{where}: tensor 'log_std' has shape "
                    f"{tuple(self._log_std.shape)}, expected ({n_out},)"
                )
            if self.dist == "squashed_gaussian":
                lw, lb = self._log_std_head
                if lw.shape != self._head[0].shape or lb.shape != (n_out,):
                    raise ArchiveError(
                        f"{where}: tensor log_std_head.weight has shape {tuple(lw.T.shape)} "
                        f"and log_std_head.bias {tuple(lb.shape)}, expected "
                        f"{tuple(self._head[0].T.shape)} and ({n_out},)"
                    )
        self._width = int(np.prod(self.obs_shape))
        if self.dist == "gaussian":
            self._std = np.exp(self._log_std)  # what every stochastic act() scales by
        self.rng = np.random.default_rng(seed)

    @staticmethod
    def _read_obs_norm(
        tensors: Mapping[str, np.ndarray], arch: Mapping[str, Any], where: str, obs_shape: list[int]
    ) -> ObsNormalizer | None:
        """The version's observation statistics (float64 as stored), checked against
        ``arch["obs_norm"]`` and ``obs_shape``; ``None`` when it has none."""
        flag = arch.get("obs_norm", False)
        if not isinstance(flag, bool):
            raise ArchiveError(f"{where}: architecture field 'obs_norm' is {flag!r}, not a bool")
        try:
            norm = ObsNormalizer.from_tensors(tensors)
        except ArchiveError as exc:
            raise ArchiveError(f"{where}: {exc}") from None
        if flag and norm is None:
            raise ArchiveError(
                f"{where}: the architecture says obs_norm but the file has no {OBS_PREFIX}.* "
                f"tensors (its observation statistics); restore it from a copy"
            )
        if norm is not None and not flag:
            raise ArchiveError(
                f"{where}: the file has {OBS_PREFIX}.* tensors but its architecture lacks "
                f"obs_norm; restore it from a copy"
            )
        if norm is not None and list(norm.shape) != list(obs_shape):
            raise ArchiveError(
                f"{where}: tensor {OBS_PREFIX}.mean has shape {norm.shape}, expected "
                f"obs_shape {tuple(obs_shape)}"
            )
        return norm

    def seed(self, seed: int | None) -> None:
        """Reseed the generator of stochastic actions."""
        self.rng = np.random.default_rng(seed)

    def _latent(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs)
        if x.ndim < 1 or (
            x.shape[1:] != self.obs_shape and int(np.prod(x.shape[1:])) != self._width
        ):
            raise ArchiveError(
                f"{self._where} expects observations of shape "
                f"{self.obs_shape}, got {tuple(np.shape(obs)[1:])}: the env "
                f"does not match the one it was trained on"
            )
        if self.obs_norm is not None:  # what the learner's network saw (VecNormalize)
            x = self.obs_norm.normalize(x.reshape(len(x), *self.obs_shape))
        x = np.asarray(x, dtype=np.float32).reshape(len(x), self._width)  # also for n = 0
        for w, b in self._hidden:
            x = self._act_fn(x @ w + b)
        return x

    def forward(self, obs: np.ndarray) -> np.ndarray:
        """Logits (categorical) or the action mean before clipping/squashing, per row."""
        w, b = self._head
        return self._latent(obs) @ w + b

    def action_probs(self, obs: np.ndarray) -> np.ndarray:
        """Action probabilities of a categorical policy, shape ``(n, n_actions)``."""
        if self.dist != "categorical":
            raise ValueError("action_probs is only defined for Discrete action spaces")
        logits = self.forward(obs)
        logits = logits - logits.max(axis=1, keepdims=True)
        p = np.exp(logits)
        return p / p.sum(axis=1, keepdims=True)

    def act(
        self,
        obs: np.ndarray,
        deterministic: bool = False,
        rngs: Sequence[np.random.Generator] | None = None,
    ) -> np.ndarray:
        """Actions for a batch of observations, one row per agent.

        Args:
            obs: one observation per row.
            deterministic: the most likely action (no noise drawn).
            rngs: one generator per row to sample that row's noise from (evaluation: each
                episode its own, :class:`~spwrap.env.opponents.EpisodeNoise`); default the
                policy's own generator for the whole batch.
        """
        latent = self._latent(obs)
        w, b = self._head
        out = latent @ w + b
        n = len(out)
        if rngs is not None and len(rngs) != n:
            raise ValueError(f"rngs: {len(rngs)} generators for {n} observations")
        if self.dist == "categorical":
            if not deterministic:
                out = out + self._noise(out.shape, "gumbel", rngs)
            return out.argmax(axis=1)
        if self.dist == "gaussian":
            if not deterministic:
                out = out + self._std * self._noise(out.shape, "normal", rngs)
            return _clip(out.reshape((n, *self.action_shape)), self._low, self._high)
        # squashed gaussian (SAC)
        if not deterministic:
            lw, lb = self._log_std_head
            log_std = np.clip(latent @ lw + lb, -20.0, 2.0)
            out = out + np.exp(log_std) * self._noise(out.shape, "normal", rngs)
        squashed = np.tanh(out).reshape((n, *self.action_shape))
        return self._low + (squashed + 1.0) * 0.5 * (self._high - self._low)

    def _noise(
        self, shape: tuple[int, ...], kind: str, rngs: Sequence[np.random.Generator] | None
    ) -> np.ndarray:
        """Standard normal or Gumbel noise of ``shape``: from the policy's generator, or
        row by row from ``rngs``."""
        if rngs is None:
            if kind == "gumbel":
                return self.rng.gumbel(size=shape).astype(np.float32)
            return self.rng.standard_normal(shape, dtype=np.float32)
        if kind == "gumbel":
            return np.stack([g.gumbel(size=shape[1:]) for g in rngs]).astype(np.float32)
        return np.stack([g.standard_normal(shape[1:], dtype=np.float32) for g in rngs])

    @classmethod
    def from_metadata(
        cls, tensors: Mapping[str, np.ndarray], metadata: Mapping[str, str], seed: int | None = None
    ) -> FrozenPolicy:
        """Build from a safetensors file's tensors and metadata."""
        try:
            arch = json.loads(metadata[ARCH_KEY])
        except (KeyError, TypeError, ValueError, RecursionError):
            raise ArchiveError(
                f"policy file has no readable spwrap architecture metadata "
                f"({ARCH_KEY!r} holding JSON)"
            ) from None
        return cls(tensors, arch, seed=seed)


def make_arch(
    observation_space: gym.Space,
    action_space: gym.Space,
    dist: str,
    n_hidden: int,
    activation: str,
    **extra: Any,
) -> dict[str, Any]:
    """The JSON-able architecture description stored with a version's weights."""
    if not isinstance(observation_space, gym.spaces.Box):
        raise ArchiveError(f"frozen policies need a Box observation space, got {observation_space}")
    arch: dict[str, Any] = {
        "format": ARCH_FORMAT,
        "dist": dist,
        "n_hidden": n_hidden,
        "activation": activation,
        "obs_shape": list(observation_space.shape),
    }
    if isinstance(action_space, gym.spaces.Discrete):
        arch["n_actions"] = int(action_space.n)
    elif isinstance(action_space, gym.spaces.Box):
        arch["action_shape"] = list(action_space.shape)
        arch["low"] = action_space.low.astype(float).ravel().tolist()
        arch["high"] = action_space.high.astype(float).ravel().tolist()
    else:
        raise ArchiveError(f"unsupported action space {action_space}: use Discrete or Box")
    arch.update(extra)
    return arch


def arch_metadata(arch: Mapping[str, Any]) -> dict[str, str]:
    """Safetensors metadata (str -> str) holding an architecture description."""
    return {ARCH_KEY: json.dumps(dict(arch), sort_keys=True)}


class RandomOpponent:
    """Uniformly random actions: the opponent of the overhead benchmark and a sanity baseline."""

    def __init__(self, action_space: gym.Space, seed: int | None = None) -> None:
        self.action_space = action_space
        self.rng = np.random.default_rng(seed)

    def seed(self, seed: int | None) -> None:
        self.rng = np.random.default_rng(seed)

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        n = len(obs)
        space = self.action_space
        if isinstance(space, gym.spaces.Discrete):
            return self.rng.integers(space.start, space.start + space.n, size=n)
        if isinstance(space, gym.spaces.Box):
            low = np.where(np.isfinite(space.low), space.low, -1.0)
            high = np.where(np.isfinite(space.high), space.high, 1.0)
            return self.rng.uniform(low, high, size=(n, *space.shape)).astype(space.dtype)
        return np.stack([space.sample() for _ in range(n)])


class EnsembleOpponent:
    """Several frozen policies acting as one (thesis 3.2.8): the mean action for Box
    actions, an action drawn from the mean action probabilities for Discrete ones."""

    def __init__(self, members: list[FrozenPolicy], seed: int | None = None) -> None:
        if not members:
            raise ValueError("an ensemble needs at least one member")
        dists = {m.dist for m in members}
        if len(dists) != 1:
            raise ArchiveError(f"ensemble members mix action distributions {sorted(dists)}")
        self.members = members
        self.categorical = members[0].dist == "categorical"
        self.rng = np.random.default_rng(seed)

    def seed(self, seed: int | None) -> None:
        self.rng = np.random.default_rng(seed)

    def action_probs(self, obs: np.ndarray) -> np.ndarray:
        return np.mean([m.action_probs(obs) for m in self.members], axis=0)

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        if self.categorical:
            probs = self.action_probs(obs)
            if deterministic:
                return probs.argmax(axis=1)
            u = self.rng.random((len(probs), 1))
            return np.minimum((probs.cumsum(axis=1) < u).sum(axis=1), probs.shape[1] - 1)
        return np.mean([m.act(obs, deterministic) for m in self.members], axis=0)
