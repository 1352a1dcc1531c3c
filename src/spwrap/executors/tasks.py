"""A task and what every executor shares: its call in a worker, the in-flight loop.

A task is a plain top-level function and its argument. :func:`call` runs it in a worker with
the worker's threads set (:func:`set_threads`) and turns an exception into a
:class:`TaskFailed` with a one-line message, so one failing task never stops the others.
:class:`Executor` is what every executor is, its ``map`` the bookkeeping of
:func:`in_flight`: at most ``max_parallel`` tasks in flight, ``on_start(i)``
as task ``i`` is handed to a worker, ``tick()`` about every ``every`` seconds, and the tasks
still in flight stopped when the caller stops early. :class:`SerialExecutor` runs every task
in this process.
"""

from __future__ import annotations

import os
import time
import traceback
from collections import deque
from collections.abc import Callable, Hashable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

from spwrap import errors
from spwrap.errors import RunStateError, SpwrapError
from spwrap.threads import one_blas_thread

T = TypeVar("T")
R = TypeVar("R")
H = TypeVar("H", bound=Hashable)
#: Thread-count variables of the numeric libraries, set in every worker.
THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


@dataclass(frozen=True)
class TaskFailed:
    """A task that failed, as plain data: it raised (``kind``, the exception's class), or its
    worker died or could not send the result back (``kind`` empty).

    ``message`` is one line: a spwrap error's own message, an OS error's ``strerror``, else
    ``"<class>: <first line>"`` with the worker's ``traceback``. :meth:`error` raises the
    failure again in the driver: a spwrap error keeps its class, an OS error its errno and
    file (a full disk stays a full disk), anything else becomes a
    :class:`~spwrap.errors.RunStateError` that names it, the traceback as its cause.
    """

    message: str
    traceback: str = ""
    kind: str = ""
    errno: int | None = None
    filename: str | None = None

    @classmethod
    def of(cls, exc: BaseException) -> TaskFailed:
        """The failure of a task that raised ``exc``."""
        if isinstance(exc, SpwrapError):
            return cls(str(exc), kind=type(exc).__name__)
        if isinstance(exc, OSError):
            filename = None if exc.filename is None else str(exc.filename)
            return cls(exc.strerror or str(exc), kind="OSError", errno=exc.errno, filename=filename)
        first = str(exc).splitlines()[0] if str(exc) else ""
        message = f"{type(exc).__name__}: {first}".rstrip(": ")
        return cls(message, traceback.format_exc(), kind=type(exc).__name__)

    @property
    def raised(self) -> bool:
        """The task raised (else its worker died or lost the result)."""
        return bool(self.kind)

    def error(self, where: str = "on a worker") -> BaseException:
        """The exception to raise in the driver (``where`` names the worker in a message)."""
        cls = getattr(errors, self.kind, None)
        if isinstance(cls, type) and issubclass(cls, SpwrapError):
            return cls(self.message)
        if self.kind == "OSError":
            return OSError(self.errno, self.message, self.filename)
        exc = RunStateError(f"{self.message} ({where})")
        exc.__cause__ = RuntimeError(self.traceback) if self.traceback else None
        return exc


def cpu_count() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def set_threads(n: int) -> None:
    """Limit this worker's numeric libraries: torch to ``n`` threads, numpy's BLAS to one
    (:mod:`spwrap.threads`), and the thread variables of processes it starts to ``n``."""
    for var in THREAD_VARS:
        os.environ[var] = str(n)
    one_blas_thread()  # for the worker's life: it is spwrap's own process
    try:
        import torch
    except ImportError:  # pragma: no cover - torch is a dependency
        return
    torch.set_num_threads(n)


def call(fn: Callable[[T], R], item: T, threads: int | None) -> R | TaskFailed:
    """``fn(item)`` with ``threads`` set; an exception becomes a :class:`TaskFailed`."""
    if threads:
        set_threads(threads)
    try:
        return fn(item)
    except Exception as exc:
        return TaskFailed.of(exc)


class Executor:
    """Runs ``fn`` over items, at most ``max_parallel`` at once: the one ``map`` every
    executor has, kept in flight by :func:`in_flight`. A subclass says how a task is handed
    to a worker (:meth:`submit`), which handles finished (:meth:`finished`), what one came
    to (:meth:`collect`) and how the tasks still in flight are ended (:meth:`stop`);
    :meth:`close` (also on leaving a ``with`` block) releases its workers."""

    name = ""

    def __init__(self, max_parallel: int, threads: int | None) -> None:
        self.max_parallel = max_parallel
        self.threads = threads

    def map(
        self,
        fn: Callable[[T], R],
        items: Sequence[T],
        *,
        on_start: Callable[[int], None] | None = None,
        tick: Callable[[], None] | None = None,
        every: float = 1.0,
    ) -> Iterator[tuple[int, R | TaskFailed]]:
        """Yield ``(index, result)`` for every item as its task finishes, in any order."""

        def submit(i: int, item: T) -> Any:
            return self.submit(fn, i, item)

        yield from in_flight(
            items,
            self.max_parallel,
            submit,
            self.finished,
            self.collect,
            self.stop,
            on_start=on_start,
            tick=tick,
            every=every,
        )

    def submit(self, fn: Callable[[Any], Any], i: int, item: Any) -> Any:
        """Hand task ``i`` (``fn(item)``) to a worker; return its handle."""
        raise NotImplementedError

    def finished(self, handles: list[Any], timeout: float) -> Iterable[Any]:
        """Wait up to ``timeout`` seconds; return the handles whose task finished."""
        raise NotImplementedError

    def collect(self, handle: Any) -> Any:
        """A finished task's result (a :class:`TaskFailed` when its worker died)."""
        raise NotImplementedError

    def stop(self, handles: list[Any]) -> None:
        """End the tasks still in flight (the caller stopped early)."""
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self) -> Any:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class _Ticker:
    """Calls ``tick`` at most every ``every`` seconds."""

    def __init__(self, tick: Callable[[], None] | None, every: float) -> None:
        self.tick, self.every, self.last = tick, every, time.monotonic()

    def __call__(self) -> None:
        if self.tick is not None and time.monotonic() - self.last >= self.every:
            self.tick()
            self.last = time.monotonic()


def in_flight(
    items: Sequence[T],
    max_parallel: int,
    submit: Callable[[int, T], H],
    finished: Callable[[list[H], float], Iterable[H]],
    result: Callable[[H], R | TaskFailed],
    stop: Callable[[list[H]], None],
    *,
    on_start: Callable[[int], None] | None = None,
    tick: Callable[[], None] | None = None,
    every: float = 1.0,
) -> Iterator[tuple[int, R | TaskFailed]]:
    """The bookkeeping of a pool's ``map``: yield ``(index, result)`` as tasks finish.

    ``submit(i, item)`` hands task ``i`` to a worker and returns its handle, at most
    ``max_parallel`` handles at a time; ``finished(handles, every)`` waits up to ``every``
    seconds and returns the handles that finished; ``result(handle)`` collects one (a
    :class:`TaskFailed` for a worker that died). If the caller stops early (an exception,
    the generator closed), ``stop(handles)`` ends the tasks still in flight.
    """
    queue = deque(enumerate(items))
    running: dict[H, int] = {}
    ticker = _Ticker(tick, every)
    try:
        while queue or running:
            while queue and len(running) < max_parallel:
                i, item = queue.popleft()
                running[submit(i, item)] = i
                if on_start is not None:
                    on_start(i)
            for handle in finished(list(running), every):
                res = result(handle)
                yield running.pop(handle), res
            ticker()
    finally:
        if running:
            stop(list(running))


class SerialExecutor(Executor):
    """Every task in this process, one after another (``max_parallel=1``): a task is run
    when its result is collected, after ``on_start``."""

    name = "local"

    def __init__(self, threads: int | None = None) -> None:
        super().__init__(1, threads)
        self._tasks: dict[int, tuple[Callable[[Any], Any], Any]] = {}

    def submit(self, fn: Callable[[Any], Any], i: int, item: Any) -> int:
        self._tasks[i] = (fn, item)
        return i

    def finished(self, handles: list[int], timeout: float) -> list[int]:
        return handles

    def collect(self, handle: int) -> Any:
        fn, item = self._tasks.pop(handle)
        return call(fn, item, self.threads)

    def stop(self, handles: list[int]) -> None:
        for i in handles:
            self._tasks.pop(i, None)
