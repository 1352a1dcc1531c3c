"""Memory budget of a run, estimated from its config before anything is built.

Every learner of every team is built at once (``population_size`` x teams), each with its own
buffer and its own ``n_envs`` env copies. The estimate counts, per learner:

- the buffer its backend says it keeps (:attr:`~spwrap.plugins.backend.BackendSpec.memory_estimate`;
  SB3's backends say: PPO's rollout buffer, written in
  full every rollout, and SAC's replay buffer, allocated whole up front and counted as
  resident for the rows the run can fill, ``rounds x steps_per_round``), where
  ``slots = n_envs x team size``; the whole allocation of one learner must fit in the
  machine's RAM plus swap, beyond which the allocation itself fails;
- a rough constant per learner (:data:`LEARNER_BYTES`: networks, optimiser, SB3's state) and
  per env copy (:data:`ENV_COPY_BYTES`).

Over the machine's available memory (``psutil`` if installed, else ``/proc/meminfo``; no
check where neither is there), :func:`check_memory` raises a one-line ConfigError with the
estimate, the available memory and the keys to lower.

Example:
    >>> check_memory(cfg, {"predator": (16,), "prey": (16,)},
    ...              {"predator": (2,), "prey": ()}, {"predator": 3, "prey": 1})  # doctest: +SKIP
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from spwrap.errors import ConfigError
from spwrap.plugins.backend import LearnerShape

if TYPE_CHECKING:
    from spwrap.config import ResolvedConfig

#: Rough memory of one env copy (a PettingZoo env object or a slot of a batched core).
ENV_COPY_BYTES = 1 << 20
#: Rough memory of one learner besides its buffer: networks, optimiser state, SB3's objects.
LEARNER_BYTES = 16 << 20

Shape = tuple[int, ...] | int | None


def _size(shape: Shape) -> int:
    """Floats one observation or action takes: the product of its shape; a Discrete action
    (shape ``()``) is one; an int is taken as the count itself."""
    if shape is None:
        return 1
    if isinstance(shape, int):
        return max(1, shape)
    return max(1, math.prod(int(d) for d in shape))


def _fmt(n: int | float) -> str:
    for unit, scale in (("PiB", 1 << 50), ("TiB", 1 << 40), ("GiB", 1 << 30), ("MiB", 1 << 20)):
        if n >= scale or unit == "MiB":
            return f"{n / scale:.1f} {unit}"
    return f"{n} B"  # pragma: no cover


@dataclass(frozen=True)
class MemoryEstimate:
    """The estimate: ``total`` bytes, made of ``parts`` (label -> bytes, all learners of
    that label together); ``keys`` says which config keys make each part grow;
    ``allocation`` and ``allocation_part`` are the largest single buffer one learner
    allocates up front."""

    total: int
    parts: dict[str, int] = field(default_factory=dict)
    keys: dict[str, tuple[str, ...]] = field(default_factory=dict)
    allocation: int = 0
    allocation_part: str = ""

    def largest(self) -> str:
        return max(self.parts, key=lambda k: self.parts[k])


def estimate_memory(
    cfg: ResolvedConfig,
    obs_shapes: Mapping[str, Shape],
    action_shapes: Mapping[str, Shape],
    team_sizes: Mapping[str, int],
) -> MemoryEstimate:
    """Estimate the memory of the run ``cfg`` describes (see the module docstring).

    Args:
        cfg: the resolved config.
        obs_shapes: team -> observation shape of one of its agents (``space.shape``).
        action_shapes: team -> action shape (``()`` for Discrete).
        team_sizes: team -> number of agents of the team in one env copy.
    """
    raw = cfg.raw
    pop = cfg.population_size
    n_envs = raw.n_envs
    hint = raw.steps_per_round // raw.save_every
    run_steps = raw.rounds * raw.steps_per_round
    parts: dict[str, int] = {}
    keys: dict[str, tuple[str, ...]] = {}
    allocation, allocation_part = 0, ""
    for team, size in team_sizes.items():
        choice = cfg.team_algos.get(team, cfg.algo)
        prefix = f"teams.{team}.algo" if team in cfg.team_algos else "algo"
        slots = n_envs * max(1, int(size))
        shape = LearnerShape(
            _size(obs_shapes.get(team)), _size(action_shapes.get(team)), slots, hint, run_steps
        )
        need = choice.item.memory_estimate(choice.params, shape)
        if need is None:
            continue
        label = f"{team} {need.name}"
        parts[label] = pop * need.resident
        keys[label] = (*(f"{prefix}.{k}" for k in need.keys), *need.run_keys)
        if need.allocation > allocation:
            allocation, allocation_part = need.allocation, label
    n_teams = len(team_sizes)
    parts["env copies"] = n_teams * pop * n_envs * ENV_COPY_BYTES
    keys["env copies"] = ("n_envs",)
    parts["learners"] = n_teams * pop * LEARNER_BYTES
    keys["learners"] = ("population_size",)
    return MemoryEstimate(sum(parts.values()), parts, keys, allocation, allocation_part)


def _meminfo() -> dict[str, int]:
    out: dict[str, int] = {}
    with open("/proc/meminfo", encoding="ascii") as f:
        for line in f:
            name, _, rest = line.partition(":")
            fields = rest.split()
            if fields and fields[0].isdigit():
                out[name] = int(fields[0]) * (1024 if fields[1:] == ["kB"] else 1)
    return out


def machine_memory() -> tuple[int | None, int | None]:
    """``(available, RAM + swap)`` in bytes, or ``(None, None)`` where it cannot be read."""
    try:
        import psutil
    except ImportError:
        psutil = None
    if psutil is not None:
        vm = psutil.virtual_memory()
        return int(vm.available), int(vm.total + psutil.swap_memory().total)
    try:
        info = _meminfo()
        return info["MemAvailable"], info["MemTotal"] + info.get("SwapTotal", 0)
    except (OSError, KeyError, ValueError):
        return None, None


def check_memory(
    cfg: ResolvedConfig,
    obs_shapes: Mapping[str, Shape],
    action_shapes: Mapping[str, Shape],
    team_sizes: Mapping[str, int],
    available: int | None = None,
    total: int | None = None,
) -> MemoryEstimate:
    """Refuse a run that cannot fit in memory; return its estimate otherwise.

    Args:
        cfg, obs_shapes, action_shapes, team_sizes: as :func:`estimate_memory`.
        available: bytes the run may use; measured when ``None`` (no check if unknown).
        total: RAM + swap, the bound of one allocation; measured when ``None``.

    Raises:
        ConfigError: the estimate exceeds ``available``, or one learner's buffer exceeds
            ``total``; the message names the keys to lower.
    """
    est = estimate_memory(cfg, obs_shapes, action_shapes, team_sizes)
    if available is None or total is None:
        measured = machine_memory()
        available = measured[0] if available is None else available
        total = measured[1] if total is None else total
    if available is not None and est.total > available:
        part = est.largest()
        lower = list(est.keys[part])
        if cfg.population_size > 1 and "population_size" not in lower:
            lower.append("population_size")
        shown = ", ".join(
            f"{k} {_fmt(v)}" for k, v in sorted(est.parts.items(), key=lambda kv: -kv[1])[:3]
        )
        raise ConfigError(
            f"this run needs about {_fmt(est.total)} of memory ({shown}; "
            f"{cfg.population_size} learner(s) per team), but "
            f"this machine has {_fmt(available)} available: lower " + " or ".join(lower)
        )
    if total is not None and est.allocation > total:
        part = est.allocation_part
        raise ConfigError(
            f"one learner's {part} needs {_fmt(est.allocation)} up front (it is allocated "
            f"whole), more than this machine's {_fmt(total)} of RAM and swap: lower "
            + " or ".join(est.keys[part])
        )
    return est


def check_env_copies(copies: int, key: str = "n_envs", available: int | None = None) -> int:
    """Refuse ``copies`` env copies (built by a
    :class:`~spwrap.wrapper.selfplay_wrapper.SelfPlayWrapper`'s VecEnvs, one set per team)
    that cannot fit in the machine's available memory at :data:`ENV_COPY_BYTES` each;
    return the estimate in bytes. ``key`` names the setting to lower.

    Raises:
        ConfigError: the estimate exceeds ``available`` (measured when ``None``).
    """
    need = copies * ENV_COPY_BYTES
    if available is None:
        available = machine_memory()[0]
    if available is not None and need > available:
        raise ConfigError(
            f"{key}: {copies} env copies need about {_fmt(need)} of memory, but this "
            f"machine has {_fmt(available)} available: lower {key}"
        )
    return need
