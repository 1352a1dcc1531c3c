"""The Stable-Baselines3 side of the built-in backends: learners, checkpoints, export."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.vec_env import VecEnv

from spwrap.backends import PPOParams, SACParams, check_spaces
from spwrap.errors import ConfigError
from spwrap.policies import FrozenPolicy, make_arch

_ACTIVATIONS: dict[str, type[th.nn.Module]] = {"tanh": th.nn.Tanh, "relu": th.nn.ReLU,
                                                "elu": th.nn.ELU}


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
    found = {names.get(type(m)) for m in seq.modules()
             if not isinstance(m, (th.nn.Linear, th.nn.Sequential))}
    found.discard(None)
    if len(found) > 1:
        raise ConfigError(f"cannot export a policy that mixes activations {sorted(found)}")
    return found.pop() if found else "identity"


class SB3Learner:
    """One team's SB3 model, kept (with its optimizer state) across rounds.

    Args:
        model: an SB3 PPO or SAC model with an MLP policy.
    """

    def __init__(self, model: BaseAlgorithm) -> None:
        if isinstance(model, SAC):
            self.algo = "sac"
        elif isinstance(model, PPO):
            self.algo = "ppo"
        else:
            raise ConfigError(f"spwrap exports PPO and SAC models, not {type(model).__name__}")
        self.model = model

    @property
    def num_timesteps(self) -> int:
        return int(self.model.num_timesteps)

    def learn(self, steps: int, callback: BaseCallback | None = None) -> None:
        """Train for ``steps`` more timesteps (slot transitions), continuing the schedule."""
        self.model.learn(steps, callback=callback, reset_num_timesteps=False,
                         progress_bar=False)

    def set_tensorboard(self, folder: str | Path | None) -> None:
        formats = ["tensorboard"] if folder is not None else []
        self.model.set_logger(configure(str(folder) if folder else None, formats))

    def export(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Copies of the acting weights and their architecture description."""
        pol = self.model.policy
        obs_space, act_space = self.model.observation_space, self.model.action_space
        if self.algo == "sac":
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
        net = pol.actor.latent_pi if self.algo == "sac" else pol.mlp_extractor.policy_net
        arch = make_arch(obs_space, act_space, dist, n_hidden=len(hidden),
                         activation=_activation_name(net), algo=self.algo)
        return tensors, arch

    def frozen(self, seed: int | None = None) -> FrozenPolicy:
        """An immutable copy of the current acting policy, for batched inference."""
        return FrozenPolicy(*self.export(), seed=seed)

    def save(self, path: str | Path) -> None:
        """Write the full learner state: the SB3 zip (weights, optimizers, counters) and, for
        off-policy algorithms, the filled part of the replay buffer as ``.buffer.npz`` (plain
        arrays, loaded with ``allow_pickle=False``). Each file is replaced atomically."""
        path = Path(path)
        buf = getattr(self.model, "replay_buffer", None)
        if buf is not None:
            n = buf.buffer_size if buf.full else buf.pos
            arrays = {f: getattr(buf, f)[:n] for f in BUFFER_FIELDS
                      if getattr(buf, f, None) is not None}
            arrays |= {"pos": np.array(buf.pos), "full": np.array(buf.full)}
            _atomic(buffer_path(path), lambda f: np.savez(f, **arrays))
        _atomic(path, lambda f: self.model.save(f))

    def load_buffer(self, path: str | Path) -> None:
        """Restore the replay buffer saved beside checkpoint ``path`` (if there is one)."""
        buf = getattr(self.model, "replay_buffer", None)
        bpath = buffer_path(Path(path))
        if buf is None or not bpath.exists():
            return
        with np.load(bpath, allow_pickle=False) as data:
            for f in BUFFER_FIELDS:
                if f in data.files and getattr(buf, f, None) is not None:
                    n = len(data[f])
                    getattr(buf, f)[:n] = data[f]
            buf.pos = int(data["pos"])
            buf.full = bool(data["full"])


BUFFER_FIELDS = ("observations", "next_observations", "actions", "rewards", "dones", "timeouts")


def buffer_path(checkpoint: Path) -> Path:
    """Where the replay buffer of a checkpoint lives: ``<name>.buffer.npz`` beside it."""
    return checkpoint.with_suffix(".buffer.npz")


def _atomic(path: Path, write: Any) -> None:
    """``write(file)`` into a temp file beside ``path``, fsync, then rename over ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        write(f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _ppo_kwargs(params: PPOParams, venv: VecEnv, steps_hint: int | None) -> dict[str, Any]:
    n_steps, batch = params.n_steps, params.batch_size
    if steps_hint and "n_steps" not in params.model_fields_set:
        n_steps = max(8, min(n_steps, steps_hint // venv.num_envs))
    batch = min(batch, n_steps * venv.num_envs)
    return dict(learning_rate=params.learning_rate, n_steps=n_steps, batch_size=batch,
                n_epochs=params.n_epochs, gamma=params.gamma, gae_lambda=params.gae_lambda,
                clip_range=params.clip_range, ent_coef=params.ent_coef, vf_coef=params.vf_coef,
                max_grad_norm=params.max_grad_norm, device=params.device,
                policy_kwargs=dict(net_arch=list(params.net_arch),
                                   activation_fn=_ACTIVATIONS[params.activation]))


def make_ppo(venv: VecEnv, params: PPOParams, seed: int, team: str = "learner",
             steps_hint: int | None = None) -> SB3Learner:
    check_spaces("ppo", venv.action_space, team)
    model = PPO("MlpPolicy", venv, seed=seed, verbose=0, **_ppo_kwargs(params, venv, steps_hint))
    return SB3Learner(model)


def load_ppo(path: str | Path, venv: VecEnv, params: PPOParams) -> SB3Learner:
    model = PPO.load(str(path), env=venv, device=params.device)
    return SB3Learner(model)


def _sac_kwargs(params: SACParams) -> dict[str, Any]:
    ent = params.ent_coef
    return dict(learning_rate=params.learning_rate, buffer_size=params.buffer_size,
                batch_size=params.batch_size, gamma=params.gamma, tau=params.tau,
                learning_starts=params.learning_starts, train_freq=params.train_freq,
                gradient_steps=params.gradient_steps, ent_coef=ent, device=params.device,
                policy_kwargs=dict(net_arch=list(params.net_arch),
                                   activation_fn=_ACTIVATIONS[params.activation]))


def make_sac(venv: VecEnv, params: SACParams, seed: int, team: str = "learner",
             steps_hint: int | None = None) -> SB3Learner:
    check_spaces("sac", venv.action_space, team)
    model = SAC("MlpPolicy", venv, seed=seed, verbose=0, **_sac_kwargs(params))
    return SB3Learner(model)


def load_sac(path: str | Path, venv: VecEnv, params: SACParams) -> SB3Learner:
    model = SAC.load(str(path), env=venv, device=params.device)
    learner = SB3Learner(model)
    learner.load_buffer(path)
    return learner


