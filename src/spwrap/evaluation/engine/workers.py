"""Where matches are played: in this process, or on the workers of ``executor=local|ray``.

:class:`Workers` starts its executor only when an episode is to be played (a tournament read
from the cache starts none); :func:`playing_on` makes every
:class:`~spwrap.evaluation.engine.runner.MatchRunner` inside play on them, and
:func:`playing_as` does both for a command's options.

Example:
    >>> with Workers("local", max_parallel=2) as w, playing_on(w):  # doctest: +SKIP
    ...     tournament(run, opts)
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from contextvars import ContextVar
from typing import Any


class Workers:
    """The executor of ``executor=local|ray`` (options of a command that plays matches),
    started only when there is an episode to play: a tournament read from the cache starts
    no worker. A context manager; :meth:`close` stops what it started."""

    def __init__(
        self,
        name: str,
        max_parallel: int | None = None,
        address: str | None = None,
        num_cpus_per_task: float = 1.0,
    ) -> None:
        self.name = name
        self.max_parallel = max_parallel
        self.address = address
        self.num_cpus_per_task = num_cpus_per_task
        self._executor: Any = None

    @classmethod
    def of(cls, opts: Any) -> Workers | None:
        """The workers ``opts`` asks for (``executor=``, ``max_parallel=``, ``ray.*``), or
        ``None`` for this process."""
        name = getattr(opts, "executor", None)
        if name is None:
            return None
        ray = getattr(opts, "ray", None)
        return cls(
            name,
            getattr(opts, "max_parallel", None),
            getattr(ray, "address", None),
            float(getattr(ray, "num_cpus_per_task", 1.0)),
        )

    @property
    def executor(self) -> Any:
        if self._executor is None:
            from spwrap.executors import make_executor
            from spwrap.executors.ray_tasks import RayCluster

            ray = RayCluster(self.address, self.num_cpus_per_task)
            self._executor = make_executor(self.name, self.max_parallel, ray)
        return self._executor

    def close(self) -> None:
        if self._executor is not None:
            self._executor.close()
            self._executor = None

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


_WORKERS: ContextVar[Any] = ContextVar("spwrap_match_workers", default=None)


@contextmanager
def playing_on(workers: Any) -> Iterator[None]:
    """Every :class:`MatchRunner` made inside (without ``workers=``) plays on ``workers``
    (``None``: in this process); the commands wrap their work in it, so the tournament and
    crosstest engines need no executor argument."""
    token = _WORKERS.set(workers)
    try:
        yield
    finally:
        _WORKERS.reset(token)


@contextmanager
def playing_as(opts: Any) -> Iterator[None]:
    """Every match played inside goes to the workers the options ``opts`` name
    (``executor=``, :meth:`Workers.of`; none: this process), started when the first episode
    is to be played and stopped on the way out."""
    workers = Workers.of(opts)
    with ExitStack() as stack:
        if workers is not None:
            stack.enter_context(workers)
        stack.enter_context(playing_on(workers))
        yield


def current_workers() -> Any:
    """The workers of the enclosing :func:`playing_on` (``None``: this process)."""
    return _WORKERS.get()
