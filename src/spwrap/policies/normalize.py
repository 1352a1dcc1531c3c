"""Observation and reward normalisation that travels with a policy.

A learner trained with ``algo.normalize_obs=true`` acts on normalised observations, so every
version it exports must carry the statistics it was trained under, and everything that plays
the version (an opponent, a tournament match, ``play``, an ONNX export) must apply them. This
module holds the numbers and the arithmetic, in numpy (no torch, no SB3 import), with exactly
the update rule and defaults of Stable-Baselines3's ``VecNormalize``. The running
statistics behind it (mean/var/count, SB3's ``RunningMeanStd``) are in
:mod:`spwrap.policies.running_stats`.

- :class:`ObsNormalizer`: frozen statistics plus ``clip`` and ``epsilon``; ``normalize``
  equals ``VecNormalize.normalize_obs``. It is what a version carries, as safetensors
  tensors ``obs_rms.mean``, ``obs_rms.var``, ``obs_rms.count``, ``obs_rms.clip``,
  ``obs_rms.epsilon`` (:meth:`ObsNormalizer.to_tensors`).
- :class:`ObsNormalization`: the learner's running side (update while training, then
  :meth:`~ObsNormalization.freeze`).
- :class:`RewardNormalization`: ``ret_rms`` and the discounted return per env slot, stepped
  as ``VecNormalize.step_wait`` does.
- :func:`vecnormalize_state` / :func:`restore_vecnormalize`: an SB3 ``VecNormalize``'s state
  as a dict of arrays and back, so a checkpoint never needs ``VecNormalize.save`` (pickle).

Example:
    >>> norm = ObsNormalization((3,))
    >>> norm.update(np.array([[0.0, 1.0, 2.0], [2.0, 3.0, 4.0]]))
    >>> frozen = norm.freeze()
    >>> frozen.normalize(np.array([[1.0, 2.0, 3.0]])).round(3).tolist()
    [[0.0, 0.0, 0.0]]
    >>> sorted(frozen.to_tensors())
    ['obs_rms.clip', 'obs_rms.count', 'obs_rms.epsilon', 'obs_rms.mean', 'obs_rms.var']
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from spwrap.errors import ArchiveError
from spwrap.policies.running_stats import RunningMeanStd, read_tensor

#: ``VecNormalize`` defaults (stable_baselines3/common/vec_env/vec_normalize.py).
CLIP_OBS = 10.0
CLIP_REWARD = 10.0
EPSILON = 1e-8
GAMMA = 0.99
#: tensor name prefix of the observation statistics in a version's safetensors file
OBS_PREFIX = "obs_rms"
_FIELDS = ("mean", "var", "count", "clip", "epsilon")


def _clip(x: np.ndarray, bound: float) -> np.ndarray:
    """``np.clip(x, -bound, bound)``, the same values (NaN stays NaN), in two ufunc calls
    instead of ``np.clip``'s slower dispatch."""
    return np.minimum(np.maximum(x, -bound), bound)


@dataclass(frozen=True, eq=False)
class ObsNormalizer:
    """Frozen observation statistics: what a version applies before its network.

    Attributes:
        mean, var: float64 arrays of the observation shape.
        count: how many observations the statistics saw (kept for the record and to
            continue them).
        clip: normalised values are clipped to ``[-clip, clip]``.
        epsilon: added to ``var`` before the square root.
    """

    mean: np.ndarray
    var: np.ndarray
    count: float
    clip: float = CLIP_OBS
    epsilon: float = EPSILON
    _std: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "mean", np.array(self.mean, np.float64))
        object.__setattr__(self, "var", np.array(self.var, np.float64))
        self.mean.setflags(write=False)
        self.var.setflags(write=False)
        object.__setattr__(self, "_std", np.sqrt(self.var + self.epsilon))

    @property
    def shape(self) -> tuple[int, ...]:
        """The observation shape the statistics are for."""
        return tuple(self.mean.shape)

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """``clip((obs - mean) / sqrt(var + epsilon), -clip, clip)`` as float32.

        The arithmetic is SB3's ``VecNormalize.normalize_obs`` (in float64, then cast), so
        the two agree on the same statistics. ``obs`` is one observation or a batch whose
        trailing axes are :attr:`shape`.
        """
        return _clip((obs - self.mean) / self._std, self.clip).astype(np.float32)

    def scale_shift(self) -> tuple[np.ndarray, np.ndarray]:
        """float32 ``(scale, shift)`` with ``normalize(x) ~ clip(x * scale + shift)``.

        For graphs that compute in float32 (an ONNX export): ``scale = 1 / sqrt(var + eps)``
        and ``shift = -mean * scale``, both rounded once from float64.
        """
        scale = 1.0 / np.sqrt(self.var + self.epsilon)
        return scale.astype(np.float32), (-self.mean * scale).astype(np.float32)

    def to_tensors(self, prefix: str = OBS_PREFIX) -> dict[str, np.ndarray]:
        """The statistics as float64 arrays for a safetensors file (scalars are 0-d)."""
        return {
            f"{prefix}.mean": self.mean.copy(),
            f"{prefix}.var": self.var.copy(),
            f"{prefix}.count": np.array(self.count, np.float64),
            f"{prefix}.clip": np.array(self.clip, np.float64),
            f"{prefix}.epsilon": np.array(self.epsilon, np.float64),
        }

    @classmethod
    def from_tensors(
        cls, tensors: Mapping[str, np.ndarray], prefix: str = OBS_PREFIX
    ) -> ObsNormalizer | None:
        """Read the statistics back from a version's tensors; ``None`` when it has none.

        Raises:
            ArchiveError: some but not all of the tensors are there, or one is malformed.
        """
        keys = [f"{prefix}.{f}" for f in _FIELDS]
        present = [k for k in keys if k in tensors]
        if not present:
            return None
        if len(present) != len(keys):
            missing = ", ".join(k for k in keys if k not in tensors)
            raise ArchiveError(f"normalisation statistics lack tensor {missing}")
        rms = RunningMeanStd.from_arrays(tensors, prefix)
        clip = float(read_tensor(tensors, f"{prefix}.clip", ()))
        epsilon = float(read_tensor(tensors, f"{prefix}.epsilon", ()))
        if clip <= 0 or epsilon < 0:
            raise ArchiveError(f"tensor {prefix}.clip must be positive, {prefix}.epsilon >= 0")
        return cls(rms.mean, rms.var, rms.count, clip, epsilon)

    @classmethod
    def from_vecnormalize(cls, venv: Any) -> ObsNormalizer:
        """The current observation statistics of an SB3 ``VecNormalize`` (Box observations)."""
        rms = RunningMeanStd.from_sb3(venv.obs_rms)
        return cls(rms.mean, rms.var, rms.count, float(venv.clip_obs), float(venv.epsilon))


class ObsNormalization:
    """A learner's running observation statistics: updated while it trains.

    Args:
        shape: the observation shape.
        clip, epsilon: as ``VecNormalize``'s ``clip_obs`` and ``epsilon``.

    Attributes:
        rms: the running statistics. training: ``update`` is a no-op when false.
    """

    def __init__(
        self, shape: tuple[int, ...], clip: float = CLIP_OBS, epsilon: float = EPSILON
    ) -> None:
        self.rms = RunningMeanStd(shape)
        self.clip, self.epsilon = float(clip), float(epsilon)
        self.training = True

    def update(self, obs: np.ndarray) -> None:
        """Add a batch of observations (rows on axis 0) while training."""
        if self.training:
            self.rms.update(obs)

    def freeze(self) -> ObsNormalizer:
        """An immutable copy of the statistics now: what an exported version carries."""
        return ObsNormalizer(self.rms.mean, self.rms.var, self.rms.count, self.clip, self.epsilon)

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        """Normalise with the current statistics (see :meth:`ObsNormalizer.normalize`)."""
        std = np.sqrt(self.rms.var + self.epsilon)
        return _clip((obs - self.rms.mean) / std, self.clip).astype(np.float32)

    def state(self, prefix: str = OBS_PREFIX) -> dict[str, np.ndarray]:
        """Everything needed to continue bit-exactly, as arrays (for a checkpoint)."""
        return self.freeze().to_tensors(prefix)

    @classmethod
    def from_state(
        cls, arrays: Mapping[str, np.ndarray], prefix: str = OBS_PREFIX
    ) -> ObsNormalization:
        """Continue from :meth:`state`.

        Raises:
            ArchiveError: the arrays are missing or malformed.
        """
        frozen = ObsNormalizer.from_tensors(arrays, prefix)
        if frozen is None:
            raise ArchiveError(f"checkpoint has no {prefix}.* normalisation tensors")
        new = cls(frozen.shape, frozen.clip, frozen.epsilon)
        new.rms = RunningMeanStd.from_arrays(arrays, prefix)
        return new


class RewardNormalization:
    """Reward scaling by the running variance of the discounted return (``VecNormalize``).

    Args:
        num_envs: the number of env slots (one discounted return each).
        gamma: the discount of the return (the algorithm's ``gamma``).
        clip, epsilon: as ``VecNormalize``'s ``clip_reward`` and ``epsilon``.

    Attributes:
        ret_rms: running statistics of the discounted returns (scalar).
        returns: ``(num_envs,)`` float64 discounted return of each slot's current episode.
        training: :meth:`step` updates the statistics only when true.
    """

    def __init__(
        self,
        num_envs: int,
        gamma: float = GAMMA,
        clip: float = CLIP_REWARD,
        epsilon: float = EPSILON,
    ) -> None:
        self.ret_rms = RunningMeanStd(())
        self.returns = np.zeros(num_envs)
        self.gamma, self.clip, self.epsilon = float(gamma), float(clip), float(epsilon)
        self.training = True

    def reset(self) -> None:
        """All episodes start again (``VecNormalize.reset``): returns go to zero."""
        self.returns = np.zeros(len(self.returns))

    def normalize(self, rewards: np.ndarray) -> np.ndarray:
        """``clip(rewards / sqrt(ret_rms.var + epsilon), -clip, clip)`` as float32."""
        out = np.clip(rewards / np.sqrt(self.ret_rms.var + self.epsilon), -self.clip, self.clip)
        return np.asarray(out).astype(np.float32)

    def step(self, rewards: np.ndarray, dones: np.ndarray) -> np.ndarray:
        """One VecEnv step: update the returns and statistics, normalise, end episodes.

        The order is ``VecNormalize.step_wait``'s: ``returns = returns * gamma + rewards``
        and ``ret_rms.update(returns)`` (while training), then scale ``rewards``, then zero
        the returns of the slots in ``dones``.
        """
        if self.training:
            self.returns = self.returns * self.gamma + rewards
            self.ret_rms.update(self.returns)
        out = self.normalize(rewards)
        self.returns[np.asarray(dones, dtype=bool)] = 0
        return out

    def state(self, prefix: str = "ret_rms") -> dict[str, np.ndarray]:
        """Everything needed to continue bit-exactly, as float64 arrays (for a checkpoint)."""
        out = self.ret_rms.to_arrays(prefix)
        out[f"{prefix}.returns"] = np.array(self.returns, np.float64)
        out[f"{prefix}.gamma"] = np.array(self.gamma, np.float64)
        out[f"{prefix}.clip"] = np.array(self.clip, np.float64)
        out[f"{prefix}.epsilon"] = np.array(self.epsilon, np.float64)
        return out

    @classmethod
    def from_state(
        cls, arrays: Mapping[str, np.ndarray], prefix: str = "ret_rms"
    ) -> RewardNormalization:
        """Continue from :meth:`state`.

        Raises:
            ArchiveError: the arrays are missing or malformed.
        """
        returns = read_tensor(arrays, f"{prefix}.returns")
        if returns.ndim != 1:
            raise ArchiveError(f"tensor {prefix}.returns must be 1-D, got shape {returns.shape}")
        new = cls(
            len(returns),
            float(read_tensor(arrays, f"{prefix}.gamma", ())),
            float(read_tensor(arrays, f"{prefix}.clip", ())),
            float(read_tensor(arrays, f"{prefix}.epsilon", ())),
        )
        new.ret_rms = RunningMeanStd.from_arrays(arrays, prefix)
        if new.ret_rms.mean.shape != ():
            raise ArchiveError(f"tensor {prefix}.mean must be a scalar")
        new.returns = returns
        return new


def vecnormalize_state(venv: Any) -> dict[str, np.ndarray]:
    """An SB3 ``VecNormalize``'s state as float64 arrays: no pickle, safetensors-ready.

    Holds ``obs_rms.*`` (statistics, ``clip_obs``, ``epsilon``), ``ret_rms.*`` (statistics,
    discounted returns, ``gamma``, ``clip_reward``, ``epsilon``) and the two switches as 0-d
    arrays ``vecnormalize.norm_obs`` / ``vecnormalize.norm_reward``.
    """
    out = ObsNormalizer.from_vecnormalize(venv).to_tensors()
    ret = RewardNormalization(venv.num_envs, venv.gamma, venv.clip_reward, venv.epsilon)
    ret.ret_rms = RunningMeanStd.from_sb3(venv.ret_rms)
    ret.returns = np.array(venv.returns, np.float64)
    out.update(ret.state())
    out["vecnormalize.norm_obs"] = np.array(float(venv.norm_obs))
    out["vecnormalize.norm_reward"] = np.array(float(venv.norm_reward))
    return out


def restore_vecnormalize(venv: Any, state: Mapping[str, np.ndarray]) -> None:
    """Put :func:`vecnormalize_state`'s arrays back into an SB3 ``VecNormalize``.

    Raises:
        ArchiveError: the arrays are missing, malformed, or for another observation shape or
            number of env slots.
    """
    obs = ObsNormalization.from_state(state)
    ret = RewardNormalization.from_state(state)
    if obs.rms.mean.shape != np.shape(venv.obs_rms.mean):
        raise ArchiveError(
            f"normalisation statistics are for observations of shape {obs.rms.mean.shape}, "
            f"the env has {np.shape(venv.obs_rms.mean)}"
        )
    if len(ret.returns) != venv.num_envs:
        raise ArchiveError(
            f"normalisation state is for {len(ret.returns)} env slots, the env has {venv.num_envs}"
        )
    for rms, mine in ((venv.obs_rms, obs.rms), (venv.ret_rms, ret.ret_rms)):
        rms.mean, rms.var, rms.count = mine.mean, mine.var, mine.count
    venv.returns = ret.returns
    venv.clip_obs, venv.clip_reward = obs.clip, ret.clip
    venv.epsilon, venv.gamma = obs.epsilon, ret.gamma
    venv.norm_obs = bool(read_tensor(state, "vecnormalize.norm_obs", ()))
    venv.norm_reward = bool(read_tensor(state, "vecnormalize.norm_reward", ()))
