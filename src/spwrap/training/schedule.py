"""When and where the phases of a run train.

A run's phases are numbered: phase ``seq`` (from 1; 0 is the initial versions) is
``(round, team, population)`` in the order rounds -> ``team_order`` -> populations. The
populations of one team in one round start from committed state only (a learner's opponents
are other teams' versions), so they form a batch that may train at once on workers
(``executor=local|ray``); :class:`InProcess` trains them here, one after another
(``executor=null``), through the same function and to the same bits.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from spwrap.config.schema import ResolvedConfig, RunConfig, resolve
from spwrap.config.tree import normalize
from spwrap.errors import ConfigError

#: ``(seq, round, team, population)`` of one phase.
Phase = tuple[int, int, str, int]


class InProcess:
    """``executor=null``: each task in this process, when the driver asks for the next
    result (so it commits a phase before the next one starts), exceptions as raised."""

    name = "in-process"
    max_parallel = 1
    in_process = True

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        for i, item in enumerate(items):
            yield i, fn(item)

    def close(self) -> None:
        pass


def _local_parallel(raw: RunConfig, population_size: int) -> int:
    """Learners of a team that train at once with ``executor=local``: they share the cores."""
    from spwrap.executors.tasks import cpu_count

    return min(raw.max_parallel or cpu_count(), population_size)


def uses_workers(raw: RunConfig, population_size: int) -> bool:
    """Whether the phases train on workers (other processes) rather than here."""
    if raw.executor is None:
        return False
    return raw.executor != "local" or _local_parallel(raw, population_size) > 1


def check_workers_resolve(cfg: ResolvedConfig, why: str | None = None) -> None:
    """Refuse, before anything is written, a run whose workers could not build it.

    A worker resolves the run's config again with the process-wide registry (the plugins of
    the installed packages' entry points), and so does the online gauntlet
    (``eval_every``), which opens the run as evaluation does. A plugin registered only in
    the registry the caller passed (``api.run(..., registry=...)``) is unknown there.

    Args:
        cfg: the resolved config.
        why: what needs it and the way out (default: the workers of ``executor``).
    """
    from spwrap.plugins.registry import get_registry

    try:
        resolve(normalize(cfg.as_dict()), get_registry())
    except ConfigError as exc:
        what, way = (
            (
                f"executor={cfg.raw.executor}: the learners train on workers",
                "train with executor=null",
            )
            if why is None
            else (why, "leave eval_every out")
        )
        raise ConfigError(
            f"{what}, which load plugins from the installed packages' 'spwrap' entry "
            f"points, and there {exc}; register the plugin through an entry point, or {way}"
        ) from None


def open_executor(raw: RunConfig, population_size: int) -> Any:
    """Where phases run: :class:`InProcess` (``executor=null``, or ``local`` with one learner
    at a time), else the executor of :mod:`spwrap.executors`, at most one task per learner
    of a team."""
    if not uses_workers(raw, population_size):
        # executor=null, or local with nothing at once: here (the same run either way)
        return InProcess()
    from spwrap.executors import make_executor
    from spwrap.executors.ray_tasks import RayCluster

    name, most = raw.executor, raw.max_parallel
    assert name is not None
    if name == "local":  # the cores shared by the learners that train at once
        most = _local_parallel(raw, population_size)
    ray = RayCluster(raw.ray.address, raw.ray.num_cpus_per_task)
    ex = make_executor(name, most, ray, threads=raw.threads)
    ex.max_parallel = min(ex.max_parallel, population_size)
    return ex


@dataclass(frozen=True)
class Schedule:
    """The phases of a run of ``rounds`` rounds over ``team_order`` with ``population_size``
    learners per team."""

    rounds: int
    team_order: tuple[str, ...]
    population_size: int

    def __len__(self) -> int:
        return self.rounds * len(self.team_order) * self.population_size

    def phases(self, start: int = 0) -> Iterator[tuple[int, str, int]]:
        """(round, team, population) of every phase from index ``start``, made lazily."""
        per_round = len(self.team_order) * self.population_size
        for i in range(start, len(self)):
            rnd, rest = divmod(i, per_round)
            team, pop = divmod(rest, self.population_size)
            yield rnd, self.team_order[team], pop

    def batches(self, start: int = 0) -> Iterator[list[Phase]]:
        """Every phase after ``start``, grouped: the populations of one team in one round (or
        the rest of them, on resume), which train at once with an executor. Made lazily."""
        numbered = ((seq, *ph) for seq, ph in enumerate(self.phases(start), start=start + 1))
        for _, group in itertools.groupby(numbered, key=lambda p: (p[1], p[2])):
            yield list(group)
