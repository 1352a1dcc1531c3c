"""Stable-Baselines3 learners: the :class:`~spwrap.plugins.backend.Learner` of the built-in PPO and
SAC, and of any SB3-style algorithm with an MLP policy (sb3-contrib's TRPO and TQC use it).

:class:`SB3Learner` wraps an SB3 model: on-policy algorithms with an ``ActorCriticPolicy``
(PPO, TRPO, A2C) and off-policy ones with a squashed-gaussian actor (SAC, TQC). It adapts
spwrap's :class:`~spwrap.plugins.backend.LearnCallbacks` to an SB3 ``BaseCallback``, exports the
acting network as :class:`~spwrap.policies.frozen.FrozenPolicy` tensors, and saves its full state
as safetensors and JSON (never pickle) in the format of :mod:`spwrap.builtin.sb3.checkpoint`,
whose :func:`~spwrap.builtin.sb3.checkpoint.load_learner` reads it back after checking
every file's sha256. PPO and SAC themselves are made in :mod:`spwrap.builtin.sb3.algos`.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import safetensors.numpy
import safetensors.torch
import torch as th
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import KVWriter, Logger, configure
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecNormalize

from spwrap.builtin.sb3.checkpoint import (
    ADAM_STATE,
    BUFFER_FIELDS,
    CHECKPOINT_FORMAT,
    COUNTERS,
    FORMAT_META,
    NORM,
    SIZES,
    check_doc,
    checkpoint_error,
    checkpoint_files,
    first_line,
    param_group_from_json,
    take_tensor,
)
from spwrap.errors import ArchiveError, ConfigError
from spwrap.plugins.backend import LearnCallbacks
from spwrap.policies.frozen import FrozenPolicy, make_arch
from spwrap.policies.normalize import ObsNormalizer, restore_vecnormalize, vecnormalize_state
from spwrap.storage.archive import atomic_write

_ACTIVATIONS: dict[str, type[th.nn.Module]] = {
    "tanh": th.nn.Tanh,
    "relu": th.nn.ReLU,
    "elu": th.nn.ELU,
}


def mlp_policy_kwargs(net_arch: list[int], activation: str) -> dict[str, Any]:
    """SB3 ``policy_kwargs`` of an MLP policy that :meth:`SB3Learner.export` can export:
    ``net_arch`` hidden sizes, one activation (``tanh``, ``relu`` or ``elu``)."""
    return {"net_arch": list(net_arch), "activation_fn": _ACTIVATIONS[activation]}


def _linear_layers(seq: th.nn.Module) -> list[th.nn.Linear]:
    return [m for m in seq.modules() if isinstance(m, th.nn.Linear)]


def _tensors(prefix: str, layers: list[th.nn.Linear]) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    for i, layer in enumerate(layers):
        out[f"{prefix}.{i}.weight"] = layer.weight.detach().cpu().numpy().copy()
        out[f"{prefix}.{i}.bias"] = layer.bias.detach().cpu().numpy().copy()
    return out


def _activation_name(seq: th.nn.Module) -> str:
    names = {cls: name for name, cls in _ACTIVATIONS.items()}
    found: set[str] = {
        names[type(m)]
        for m in seq.modules()
        if not isinstance(m, (th.nn.Linear, th.nn.Sequential)) and type(m) in names
    }
    if len(found) > 1:
        raise ConfigError(f"cannot export a policy that mixes activations {sorted(found)}")
    return found.pop() if found else "identity"


class _LastValues(KVWriter):
    """An SB3 log output that keeps the numbers of the last dump (:meth:`SB3Learner.metrics`)."""

    def __init__(self) -> None:
        self.values: dict[str, float] = {}

    def write(self, key_values: dict[str, Any], key_excluded: Any, step: int = 0) -> None:
        self.values = _numbers(key_values)

    def close(self) -> None:
        pass


def _numbers(values: dict[str, Any]) -> dict[str, float]:
    return {
        k: float(v)
        for k, v in values.items()
        if isinstance(v, (int, float, np.number)) and not isinstance(v, bool)
    }


class _Callbacks(BaseCallback):
    """spwrap's :class:`~spwrap.plugins.backend.LearnCallbacks` as an SB3 callback."""

    def __init__(self, callbacks: LearnCallbacks) -> None:
        super().__init__()
        self.callbacks = callbacks

    def _on_rollout_start(self) -> None:
        self.callbacks.on_rollout_start()

    def _on_step(self) -> bool:
        self.callbacks.on_step(int(self.num_timesteps), self.locals["dones"], self.locals["infos"])
        return True

    def _on_training_end(self) -> None:
        self.callbacks.on_learn_end(int(self.num_timesteps))


class SB3Learner:
    """One team's SB3 model, kept (with its optimizer state) across rounds: a
    :class:`~spwrap.plugins.backend.Learner`.

    Args:
        model: an SB3 model with an MLP policy: on-policy with an ``ActorCriticPolicy``
            (PPO, TRPO, ...) or off-policy with a squashed-gaussian actor (SAC, TQC, ...).
        algo: the backend's name (``algo=``); PPO's and SAC's by default.

    Raises:
        ConfigError: a model of another kind (its policy cannot be exported).
    """

    def __init__(self, model: BaseAlgorithm, algo: str | None = None) -> None:
        if algo is None:
            algo = "sac" if isinstance(model, SAC) else "ppo" if isinstance(model, PPO) else None
        actor = getattr(model.policy, "actor", None)
        if isinstance(model, OffPolicyAlgorithm) and all(
            hasattr(actor, a) for a in ("latent_pi", "mu", "log_std")
        ):
            self.off_policy = True
        elif isinstance(model, OnPolicyAlgorithm) and hasattr(model.policy, "mlp_extractor"):
            self.off_policy = False
        else:
            algo = None
        if algo is None:
            raise ConfigError(
                f"spwrap exports SB3 models with an actor-critic MLP policy or a "
                f"squashed-gaussian actor (PPO, SAC, TRPO, TQC), not {type(model).__name__}"
            )
        self.algo = algo
        self.model = model
        self._last = _LastValues()
        self.model.set_logger(Logger(None, [self._last]))

    @property
    def num_timesteps(self) -> int:
        return int(self.model.num_timesteps)

    def begin_phase(self, seed: int) -> None:
        """Seed random, numpy and torch, and the action space, from ``seed``; the next
        :meth:`learn` starts fresh episodes (SB3 resets the env)."""
        set_random_seed(seed)
        self.model.action_space.seed(seed)
        self.model._last_obs = None  # SB3 resets the env at the next learn()

    def learn(self, steps: int, callbacks: LearnCallbacks | None = None) -> None:
        """Train for ``steps`` more timesteps (slot transitions), continuing the schedule."""
        self.model.learn(
            steps,
            callback=_Callbacks(callbacks) if callbacks is not None else None,
            reset_num_timesteps=False,
            progress_bar=False,
        )

    def metrics(self) -> dict[str, float]:
        """The numbers SB3 logged last (``train/loss``, ``train/entropy_loss``, ...)."""
        return self._last.values | _numbers(self.model.logger.name_to_value)

    def set_tensorboard(self, folder: str | Path | None) -> None:
        if folder is None:
            logger = Logger(None, [self._last])
        else:
            logger = configure(str(folder), ["tensorboard"])
            logger.output_formats.append(self._last)
        self.model.set_logger(logger)

    def close(self) -> None:
        self.model.logger.close()

    def export(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Copies of the acting weights and their architecture description."""
        pol: Any = self.model.policy  # SB3's policies type their parts loosely
        obs_space, act_space = self.model.observation_space, self.model.action_space
        if self.off_policy:
            hidden = _linear_layers(pol.actor.latent_pi)
            tensors = _tensors("hidden", hidden)
            tensors["head.weight"] = pol.actor.mu.weight.detach().cpu().numpy().copy()
            tensors["head.bias"] = pol.actor.mu.bias.detach().cpu().numpy().copy()
            tensors["log_std_head.weight"] = pol.actor.log_std.weight.detach().cpu().numpy().copy()
            tensors["log_std_head.bias"] = pol.actor.log_std.bias.detach().cpu().numpy().copy()
            dist = "squashed_gaussian"
        else:
            hidden = _linear_layers(pol.mlp_extractor.policy_net)
            tensors = _tensors("hidden", hidden)
            tensors["head.weight"] = pol.action_net.weight.detach().cpu().numpy().copy()
            tensors["head.bias"] = pol.action_net.bias.detach().cpu().numpy().copy()
            if isinstance(act_space, gym.spaces.Box):
                tensors["log_std"] = pol.log_std.detach().cpu().numpy().copy()
                dist = "gaussian"
            else:
                dist = "categorical"
        net = pol.actor.latent_pi if self.off_policy else pol.mlp_extractor.policy_net
        arch = make_arch(
            obs_space,
            act_space,
            dist,
            n_hidden=len(hidden),
            activation=_activation_name(net),
            algo=self.algo,
        )
        vn = self.vecnormalize
        if vn is not None and vn.norm_obs:  # the version acts on what the learner saw
            tensors |= ObsNormalizer.from_vecnormalize(vn).to_tensors()
            arch["obs_norm"] = True
        return tensors, arch

    @property
    def vecnormalize(self) -> VecNormalize | None:
        """The ``VecNormalize`` the model learns through (``algo.normalize_obs`` or
        ``algo.normalize_reward``), else ``None``."""
        return self.model.get_vec_normalize_env()

    def frozen(self, seed: int | None = None) -> FrozenPolicy:
        """An immutable copy of the current acting policy, for batched inference."""
        return FrozenPolicy(*self.export(), seed=seed)

    # --- checkpoints (no pickle: safetensors + JSON) ------------------------------------
    def _optimizers(self) -> dict[str, th.optim.Optimizer]:
        """The optimizers whose state a checkpoint keeps, by name."""
        m: Any = self.model  # the attributes differ between algorithms
        if not self.off_policy:
            return {"policy": m.policy.optimizer}
        opts = {"actor": m.actor.optimizer, "critic": m.critic.optimizer}
        if m.ent_coef_optimizer is not None:
            opts["ent_coef"] = m.ent_coef_optimizer
        return opts

    def _extra(self) -> dict[str, th.Tensor]:
        """Learner tensors outside the policy: the off-policy entropy coefficient (named
        ``sac.*`` for every off-policy algorithm)."""
        if not self.off_policy:
            return {}
        m: Any = self.model
        if m.ent_coef_optimizer is not None:
            return {"sac.log_ent_coef": m.log_ent_coef}
        return {"sac.ent_coef_tensor": m.ent_coef_tensor}

    def _sizes(self) -> dict[str, int]:
        """Model sizes that ``make_*`` derives from the config and ``steps_hint``."""
        return {k: int(getattr(self.model, k)) for k in SIZES[self.off_policy]}

    def _counters(self) -> dict[str, int | float]:
        return {k: t(getattr(self.model, k)) for k, t in COUNTERS.items() if hasattr(self.model, k)}

    def state(self) -> tuple[dict[str, th.Tensor], dict[str, Any]]:
        """The learner's full state as tensors and a JSON-able document (see :meth:`save`)."""
        tensors = {f"policy.{k}": v for k, v in self.model.policy.state_dict().items()}
        groups: dict[str, list[dict[str, Any]]] = {}
        for name, opt in self._optimizers().items():
            sd = opt.state_dict()
            for idx, st in sd["state"].items():
                for key, value in st.items():
                    if not isinstance(value, th.Tensor):  # a float step (older torch)
                        value = th.tensor(value, dtype=th.float32)
                    tensors[f"optim.{name}.{idx}.{key}"] = value
            groups[name] = [
                {k: v for k, v in g.items() if k != "params"} for g in sd["param_groups"]
            ]
        tensors |= self._extra()
        vn = self.vecnormalize
        if vn is not None:  # float64, exactly as VecNormalize keeps them
            tensors |= {f"{NORM}.{k}": th.from_numpy(v) for k, v in vecnormalize_state(vn).items()}
        tensors["rng.torch"] = th.get_rng_state()
        tensors = {k: v.detach().cpu().contiguous() for k, v in tensors.items()}
        doc: dict[str, Any] = {
            "format": CHECKPOINT_FORMAT,
            "algo": self.algo,
            "sizes": self._sizes(),
            "counters": self._counters(),
            "optimizers": groups,
        }
        buf = getattr(self.model, "replay_buffer", None)
        if buf is not None:
            doc["buffer"] = {"pos": int(buf.pos), "full": bool(buf.full)}
        return tensors, doc

    def save(self, path: str | Path, root: str | Path | None = None) -> dict[str, str]:
        """Write the full learner state, without pickle, as files sharing one stem.

        ``<stem>.safetensors`` holds the policy ``state_dict`` (``policy.<key>``, SAC's target
        critics included), every optimizer's per-parameter state
        (``optim.<name>.<param_index>.<exp_avg|exp_avg_sq|step>``), SAC's ``sac.log_ent_coef``
        and torch's RNG state (``rng.torch``, uint8); ``<stem>.json`` the format version,
        the model sizes (PPO's ``n_steps``, ``batch_size``), the counters and the optimizers'
        ``param_groups`` scalars; for SAC,
        ``<stem>.buffer.safetensors`` the filled part of the replay buffer (plain arrays; its
        ``pos``/``full`` are in the JSON). Each file is replaced atomically.

        Args:
            path: the ``.safetensors`` file; the others go beside it.
            root: the folder the returned names are relative to (default: ``path``'s).

        Returns:
            ``{posix name relative to root: sha256 hex}`` of every file written.
        """
        files = checkpoint_files(path, self.off_policy)
        root = Path(root) if root is not None else files["state"].parent
        tensors, doc = self.state()
        blobs: dict[Path, bytes] = {}
        buf = getattr(self.model, "replay_buffer", None)
        if buf is not None:
            n = buf.buffer_size if buf.full else buf.pos
            arrays = {
                f: np.ascontiguousarray(getattr(buf, f)[:n])
                for f in BUFFER_FIELDS
                if getattr(buf, f, None) is not None
            }
            blobs[files["buffer"]] = safetensors.numpy.save(arrays, metadata=FORMAT_META)
        blobs[files["state"]] = safetensors.torch.save(tensors, metadata=FORMAT_META)
        blobs[files["doc"]] = (
            json.dumps(doc, indent=1, sort_keys=True, allow_nan=False) + "\n"
        ).encode()
        hashes = {}
        for f, data in blobs.items():
            atomic_write(f, data)
            hashes[f.relative_to(root).as_posix()] = hashlib.sha256(data).hexdigest()
        return hashes

    def load_state(
        self,
        tensors: dict[str, th.Tensor],
        doc: dict[str, Any],
        buffer: dict[str, np.ndarray] | None,
        shown: dict[str, str],
    ) -> None:
        """Put a saved state (as :meth:`save` wrote it) into this freshly made learner.

        Raises:
            RunStateError: the state does not fit the model (keys, shapes, dtypes, types).
        """
        st, jd = shown["state"], shown["doc"]
        check_doc(
            doc,
            jd,
            algo=self.algo,
            sizes=self._sizes(),
            counters=self._counters(),
            optimizers=self._optimizers(),
            buffer=getattr(self.model, "replay_buffer", None) is not None,
        )
        tensors = dict(tensors)
        # the policy (actor, critics and SAC's target critics)
        policy_sd = self.model.policy.state_dict()
        new_sd = {}
        for key, ref in policy_sd.items():
            new_sd[key] = take_tensor(tensors, f"policy.{key}", ref.shape, ref.dtype, st)
        # optimizers
        states: dict[str, dict[int, dict[str, th.Tensor]]] = {}
        opts = self._optimizers()
        for name, opt in opts.items():
            params = [p for g in opt.param_groups for p in g["params"]]
            states[name] = {}
            for k in [k for k in tensors if k.startswith(f"optim.{name}.")]:
                parts = k.split(".")
                if (
                    len(parts) != 4
                    or not parts[2].isdigit()
                    or int(parts[2]) >= len(params)
                    or parts[3] not in ADAM_STATE
                ):
                    raise checkpoint_error(st, f"has an unexpected tensor {k!r}")
                p = params[int(parts[2])]
                shape, dtype = ((), th.float32) if parts[3] == "step" else (p.shape, p.dtype)
                states[name].setdefault(int(parts[2]), {})[parts[3]] = take_tensor(
                    tensors, k, shape, dtype, st
                )
        extra = {k: take_tensor(tensors, k, v.shape, v.dtype, st) for k, v in self._extra().items()}
        norm = self._take_norm(tensors, st)
        ref_rng = th.get_rng_state()
        rng = take_tensor(tensors, "rng.torch", ref_rng.shape, ref_rng.dtype, st)
        if tensors:
            raise checkpoint_error(st, f"has unexpected tensors {sorted(tensors)[:3]}")
        if buffer is not None:
            self._check_buffer(buffer, doc["buffer"], shown["buffer"])
        # everything checked: load
        try:
            self.model.policy.load_state_dict(new_sd, strict=True)
            for name, opt in opts.items():
                sd = opt.state_dict()
                groups = [
                    param_group_from_json(saved, fresh)
                    for saved, fresh in zip(doc["optimizers"][name], sd["param_groups"])
                ]
                opt.load_state_dict({"state": states[name], "param_groups": groups})
            with th.no_grad():
                for k, v in extra.items():
                    getattr(self.model, k.removeprefix("sac.")).copy_(v)
            th.set_rng_state(rng)
        except (RuntimeError, ValueError, KeyError, TypeError) as exc:
            raise checkpoint_error(
                st, f"does not fit this run's model ({first_line(exc)})"
            ) from None
        vn = self.vecnormalize
        if vn is not None and norm is not None:
            try:
                restore_vecnormalize(vn, norm)
            except ArchiveError as exc:
                raise checkpoint_error(
                    st, f"does not fit this run's normalisation ({exc})"
                ) from None
        for k, v in doc["counters"].items():
            setattr(self.model, k, v)
        if buffer is not None:
            buf = getattr(self.model, "replay_buffer")  # noqa: B009 (off-policy only)
            for f, arr in buffer.items():
                getattr(buf, f)[: len(arr)] = arr
            buf.pos = doc["buffer"]["pos"]
            buf.full = doc["buffer"]["full"]

    def _take_norm(self, tensors: dict[str, th.Tensor], shown: str) -> dict[str, np.ndarray] | None:
        """Pop the ``norm.*`` tensors (a ``VecNormalize``'s state) out of ``tensors``; they
        must be there exactly when this learner normalises."""
        keys = [k for k in tensors if k.startswith(f"{NORM}.")]
        if self.vecnormalize is None:
            return None  # any norm.* tensor is left over: "unexpected tensors"
        if not keys:
            raise checkpoint_error(
                shown, "has no normalisation state (norm.*), but this run normalises"
            )
        return {k.removeprefix(f"{NORM}."): tensors.pop(k).numpy() for k in keys}

    def _check_buffer(
        self, arrays: dict[str, np.ndarray], info: dict[str, Any], shown: str
    ) -> None:
        buf = getattr(self.model, "replay_buffer")  # noqa: B009 (off-policy only)
        if not 0 <= info["pos"] < buf.buffer_size:
            raise checkpoint_error(
                shown, f"records pos {info['pos']} outside the buffer of {buf.buffer_size}"
            )
        n = buf.buffer_size if info["full"] else info["pos"]
        fields = {f for f in BUFFER_FIELDS if getattr(buf, f, None) is not None}
        if set(arrays) != fields:
            raise checkpoint_error(
                shown, f"holds arrays {sorted(arrays)}, the buffer has {sorted(fields)}"
            )
        for f in fields:
            ref, arr = getattr(buf, f), arrays[f]
            if arr.dtype != ref.dtype or arr.shape != (n, *ref.shape[1:]):
                raise checkpoint_error(
                    shown,
                    f"array {f!r} is {arr.dtype}{list(arr.shape)}, the buffer "
                    f"needs {ref.dtype}{[n, *ref.shape[1:]]}",
                )
