"""Backends: the contract between spwrap and an RL library.

A backend is registered as a :class:`BackendSpec` (``algo=<name>`` selects it,
``algo.<param>=...`` sets it) whose factories make a :class:`Learner` for a self-play VecEnv.
The trainer uses a learner only through the :class:`Learner` protocol: it begins each phase
with the phase's seed, lets it learn for a number of steps with the phase's
:class:`LearnCallbacks`, exports frozen policies (weights plus an architecture description,
see :mod:`spwrap.policies`) into the archive, and saves its full state (files and their
sha256, never pickle) so that a run can resume bit for bit, in this process or on a worker.

The built-in backends (Stable-Baselines3 PPO and SAC, :mod:`spwrap.builtin.sb3.register`)
register through ``spwrap_register_backends`` like any third-party one; the plugin package
``plugins/spwrap_sb3_contrib`` adds sb3-contrib's TQC and TRPO the same way, and
:func:`spwrap.testing.check_backend` runs a backend through everything spwrap needs of it.

What a backend needs of the run beyond its learner is a part of its spec, never an ``if`` on
its name in core: :attr:`BackendSpec.memory_estimate` (the buffer one learner keeps, for
:mod:`spwrap.training.memory`; none by default) and :attr:`BackendSpec.set_threads` (its
library's threads, which the trained weights depend on; torch's by default). What a rollout
left unset means is the backend's own rule, in its own package.

This module is light: it imports neither torch nor an RL library.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, TypeVar, runtime_checkable

import gymnasium as gym
import numpy as np

from spwrap.errors import ConfigError
from spwrap.params import PluginParams


class LearnCallbacks:
    """What a learner reports while it learns; the trainer's phase subclasses it.

    A backend calls :meth:`on_rollout_start` whenever it starts collecting experience with
    the current policy (an on-policy rollout, an off-policy collection between updates),
    :meth:`on_step` after every vectorised env step, and :meth:`on_learn_end` once at the
    end of each :meth:`Learner.learn`. The defaults do nothing.
    """

    def on_rollout_start(self) -> None:
        """The learner starts collecting experience (``switch=rollout`` resamples here)."""

    def on_step(
        self, num_timesteps: int, dones: np.ndarray, infos: Sequence[dict[str, Any]]
    ) -> None:
        """One vectorised step was taken.

        Args:
            num_timesteps: the learner's timesteps after this step (all slots counted).
            dones: the VecEnv's ``dones`` of this step, one per slot.
            infos: the VecEnv's ``infos`` of this step (``outcome`` where an episode ended).
        """

    def on_learn_end(self, num_timesteps: int) -> None:
        """:meth:`Learner.learn` is about to return, at ``num_timesteps``."""


@runtime_checkable
class Learner(Protocol):
    """One team's (or population member's) trainable policy, kept across rounds.

    A learner is made by :attr:`BackendSpec.make_learner` on a VecEnv of the team (its
    ``observation_space`` and ``action_space``, ``num_envs`` slots; ``reset``/``step`` as SB3's
    ``VecEnv``) and lives as long as the run's process or the worker's phase.
    """

    #: The backend's name (``algo=``), written into every exported architecture.
    algo: str

    @property
    def num_timesteps(self) -> int:
        """Slot transitions learned from so far (grows by at least ``steps`` per learn)."""
        ...

    def begin_phase(self, seed: int) -> None:
        """Start a phase: seed every random source of the learner (the library's global ones
        included) from ``seed`` and start fresh episodes at the next :meth:`learn` (the
        trainer seeds the VecEnv itself, right after). Two learners in the same state that
        begin a phase with the same seed must then learn the same bits."""
        ...

    def learn(self, steps: int, callbacks: LearnCallbacks | None = None) -> None:
        """Train for ``steps`` more timesteps, continuing the schedule (never resetting the
        timestep counter), calling ``callbacks`` as :class:`LearnCallbacks` says."""
        ...

    def export(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Copies of the acting weights and their architecture (:func:`spwrap.policies.
        make_arch`, ``algo=`` set), from which :class:`~spwrap.policies.FrozenPolicy` acts."""
        ...

    def save(self, path: str | Path, root: str | Path) -> dict[str, str]:
        """Write the full state (weights, optimizer moments, counters, buffers, random state)
        atomically to files named after ``path`` (the state file, ``<stem>.safetensors``),
        never with pickle; return ``{path relative to root: sha256}`` of every file written."""
        ...

    def metrics(self) -> Mapping[str, float]:
        """The latest training statistics the learner logged (losses, entropy, ...), by name;
        empty before the first update."""
        ...

    def set_tensorboard(self, folder: str | Path | None) -> None:
        """Log the learner's own statistics to TensorBoard under ``folder`` (``None``: not)."""
        ...

    def close(self) -> None:
        """Release what the learner holds open (log files); the VecEnv is the caller's."""
        ...


#: The learner a factory makes (:class:`Learner` in the contract; a backend may name its own).
L_co = TypeVar("L_co", bound=Learner, covariant=True)


class MakeLearner(Protocol[L_co]):
    """``make_learner(venv, params, seed, team=, steps_hint=)`` -> a new :class:`Learner`.

    ``params`` is the backend's own parameter model; ``team`` names the team in messages;
    ``steps_hint``: the learner steps between two saved versions (an on-policy rollout left
    unset may shrink to fit it: what an unset rollout means is the backend's own rule).
    """

    def __call__(
        self, venv: Any, params: Any, seed: int, team: str = ..., steps_hint: int | None = ...
    ) -> L_co: ...


class LoadLearner(Protocol[L_co]):
    """``load_learner(path, venv, params, seed, team=, steps_hint=, hashes=)`` -> the learner
    that ``make_learner`` makes with the same arguments, its state read from the checkpoint
    whose state file is ``path``.

    ``hashes`` (run-relative file name -> sha256, as :meth:`Learner.save` returned them) must
    match every file before it is parsed. Never unpickles; a missing, corrupt or unfitting
    file raises :class:`~spwrap.errors.RunStateError`.
    """

    def __call__(
        self,
        path: str | Path,
        venv: Any,
        params: Any,
        seed: int,
        team: str = ...,
        steps_hint: int | None = ...,
        hashes: dict[str, str] | None = ...,
    ) -> L_co: ...


#: Bytes of one float32 value (for a memory estimate's arithmetic).
FLOAT_BYTES = 4


@dataclass(frozen=True)
class LearnerShape:
    """What one learner's memory depends on, known from the config and the env's spaces
    before the learner is made.

    Attributes:
        obs: floats in one observation. act: floats in one action (1 for Discrete).
        slots: the env slots the learner steps (``n_envs`` x the team's agents).
        steps_hint: learner steps between two saved versions (see :class:`MakeLearner`).
        run_steps: learner steps of the whole run (``rounds x steps_per_round``).
    """

    obs: int
    act: int
    slots: int
    steps_hint: int
    run_steps: int


@dataclass(frozen=True)
class BufferNeed:
    """The experience buffer one learner keeps, as :attr:`BackendSpec.memory_estimate` says.

    Attributes:
        name: what it is called in a message (``"rollout buffer"``).
        resident: bytes it fills over the run.
        allocation: bytes allocated at once (for a buffer allocated whole up front).
        keys: the backend's parameters that make it grow (``algo.<key>`` in a message).
        run_keys: the run's keys that make it grow (``n_envs``).
    """

    name: str
    resident: int
    allocation: int
    keys: tuple[str, ...] = ()
    run_keys: tuple[str, ...] = ()


#: ``memory_estimate(params, shape)`` -> the buffer one learner with these parameters keeps
#: (:class:`BufferNeed`), or ``None`` for none worth counting.
MemoryEstimate = Callable[[Any, LearnerShape], "BufferNeed | None"]
#: ``set_threads(n)``: this process's threads of the backend's numeric library, set before
#: its learners are made (the trained weights depend on the count: it is the run's
#: ``threads``); returns what puts the previous setting back when the run ends.
SetThreads = Callable[[int], Callable[[], None]]


def no_buffer(params: Any, shape: LearnerShape) -> BufferNeed | None:
    """The default :attr:`BackendSpec.memory_estimate`: no buffer worth counting (a backend
    that keeps one says so in its spec)."""
    return None


def torch_threads(n: int) -> Callable[[], None]:
    """The default :attr:`BackendSpec.set_threads`: torch's intra-op threads (of any torch
    learners); returns what puts the previous count back."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(n)
    return lambda: torch.set_num_threads(before)


_SPACE_WORDS: dict[type[gym.Space[Any]], str] = {
    gym.spaces.Box: "continuous (Box)",
    gym.spaces.Discrete: "discrete (Discrete)",
}


@dataclass(frozen=True)
class BackendSpec:
    """A registered backend: ``algo=<name>`` selects it, ``algo.<param>=...`` sets it.

    Args:
        name: what a user types (``algo=ppo``, ``teams.prey.algo=tqc``).
        make_learner: see :class:`MakeLearner`.
        load_learner: see :class:`LoadLearner`.
        Params: the parameter model (a :class:`~spwrap.params.PluginParams`).
        doc: one line for ``spwrap plugins``.
        action_spaces: the action space types the backend learns.
        memory_estimate: see :data:`MemoryEstimate`; by default none
            (:func:`no_buffer`).
        set_threads: see :data:`SetThreads`; by default torch's threads
            (:func:`torch_threads`).
    """

    name: str
    make_learner: MakeLearner[Learner]
    load_learner: LoadLearner[Learner]
    Params: type[PluginParams]
    doc: str = ""
    action_spaces: tuple[type[gym.Space[Any]], ...] = (gym.spaces.Box, gym.spaces.Discrete)
    memory_estimate: MemoryEstimate = no_buffer
    set_threads: SetThreads = torch_threads

    def params(self, values: dict[str, Any] | None = None) -> PluginParams:
        return self.Params(**(values or {}))

    def check_spaces(self, action_space: gym.Space[Any], team: str) -> None:
        """Refuse an action space the backend cannot learn, with a one-line reason."""
        if not isinstance(action_space, (gym.spaces.Box, gym.spaces.Discrete)):
            raise ConfigError(
                f"team {team!r}: action space {action_space} is not supported; "
                f"spwrap supports Discrete and Box"
            )
        if not isinstance(action_space, self.action_spaces):
            wanted = " or ".join(_SPACE_WORDS.get(s, s.__name__) for s in self.action_spaces)
            raise ConfigError(
                f"team {team!r}: algo {self.name!r} needs a {wanted} action space, the "
                f"env gives {action_space}; use algo=ppo for this team"
            )


__all__ = [
    "FLOAT_BYTES",
    "BackendSpec",
    "BufferNeed",
    "LearnCallbacks",
    "Learner",
    "LearnerShape",
    "LoadLearner",
    "MakeLearner",
    "MemoryEstimate",
    "SetThreads",
    "no_buffer",
    "torch_threads",
]
