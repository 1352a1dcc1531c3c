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

from spwrap.config import RunConfig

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


def open_executor(raw: RunConfig, population_size: int) -> Any:
    """Where phases run: :class:`InProcess` (``executor=null``, or ``local`` with one learner
    at a time), else the executor of :mod:`spwrap.executors`, at most one task per learner
    of a team."""
    if raw.executor is None:
        return InProcess()
    from spwrap.executors import make_executor
    from spwrap.executors.tasks import cpu_count

    name, most = raw.executor, raw.max_parallel
    if name == "local":  # the cores shared by the learners that train at once
        most = min(most or cpu_count(), population_size)
        if most == 1:  # nothing trains at once: here, as executor=null (the same run)
            return InProcess()
    ex = make_executor(name, most, raw.ray.address, raw.ray.num_cpus_per_task, threads=raw.threads)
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
