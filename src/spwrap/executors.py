"""Where independent pieces of work run: in this process, in a local process pool, or on Ray.

spwrap never schedules work itself: a sweep's runs, the learners of one phase and the
matches of a tournament are handed to an existing engine. ``executor=local`` (the default)
is :mod:`concurrent.futures` over ``spawn``-ed processes on this machine and needs no
server; ``executor=ray`` submits Ray tasks, to a Ray started on this machine or to a cluster
(``ray.address=auto``). Every task sets its torch threads, so parallel tasks do not
oversubscribe the cores (two OpenMP pools on two cores run ten times slower).

A task is a plain top-level function and its argument (pickled by the engine between the
driver and its own workers: this is the driver's data, never a run directory's). A task that
raises comes back as a :class:`TaskFailed` with a one-line message, so one failing task
never stops the others.

Example:
    >>> with make_executor("local", max_parallel=2) as ex:  # doctest: +SKIP
    ...     for i, result in ex.map(train_one, cells):
    ...         print(i, result)
"""

from __future__ import annotations

import multiprocessing
import os
import traceback
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any, Literal, Protocol, TypeVar

from spwrap.errors import ConfigError, SpwrapError

T = TypeVar("T")
R = TypeVar("R")
ExecutorName = Literal["local", "ray"]
#: Thread-count variables of the numeric libraries, set in every worker.
THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


@dataclass(frozen=True)
class TaskFailed:
    """A task that raised: its one-line message and, for an unexpected error, the traceback."""

    message: str
    traceback: str = ""


def cpu_count() -> int:
    """The cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def set_threads(n: int) -> None:
    """Limit this process's numeric libraries to ``n`` threads (torch, OpenMP, BLAS)."""
    for var in THREAD_VARS:
        os.environ[var] = str(n)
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
    except SpwrapError as exc:
        return TaskFailed(str(exc))
    except Exception as exc:  # noqa: BLE001 - reported, and the other tasks go on
        first = str(exc).splitlines()[0] if str(exc) else ""
        return TaskFailed(f"{type(exc).__name__}: {first}".rstrip(": "), traceback.format_exc())


class Executor(Protocol):
    """Runs ``fn`` over items, at most ``max_parallel`` at once."""

    name: str
    max_parallel: int

    def map(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[tuple[int, R | TaskFailed]]:
        """Yield ``(index, result)`` for every item as its task finishes, in any order."""
        ...

    def close(self) -> None: ...


class _Base:
    name = ""

    def __init__(self, max_parallel: int, threads: int | None) -> None:
        self.max_parallel = max_parallel
        self.threads = threads

    def close(self) -> None:
        pass

    def __enter__(self) -> Any:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class SerialExecutor(_Base):
    """Every task in this process, one after another (``max_parallel=1``)."""

    name = "local"

    def __init__(self) -> None:
        super().__init__(1, None)

    def map(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[tuple[int, R | TaskFailed]]:
        for i, item in enumerate(items):
            yield i, call(fn, item, None)


class LocalExecutor(_Base):
    """A pool of ``spawn``-ed worker processes on this machine (no server).

    ``spawn`` rather than ``fork``: the driver may hold torch's thread pools and open
    SQLite connections, which a forked child must not inherit.
    """

    name = "local"

    def __init__(self, max_parallel: int, threads: int | None = None) -> None:
        super().__init__(max_parallel, threads or max(1, cpu_count() // max_parallel))
        self._pool = ProcessPoolExecutor(max_workers=max_parallel,
                                         mp_context=multiprocessing.get_context("spawn"))

    def map(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[tuple[int, R | TaskFailed]]:
        futures = {self._pool.submit(call, fn, item, self.threads): i
                   for i, item in enumerate(items)}
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                exc = fut.exception()
                if exc is not None:  # the worker process died (killed, out of memory)
                    yield futures[fut], TaskFailed(f"worker process died: {exc}")
                else:
                    yield futures[fut], fut.result()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class RayExecutor(_Base):
    """Ray tasks: on a Ray started here (the default) or on a cluster (``address``).

    Args:
        max_parallel: tasks in flight at once (Ray queues the rest).
        address: ``None`` starts a local Ray for this command; ``"auto"`` or
            ``"ray://host:10001"`` joins a running cluster.
        num_cpus_per_task: CPUs Ray reserves for each task; also its torch threads.
        num_cpus: CPUs of a local Ray started here (all cores by default).
    """

    name = "ray"

    def __init__(self, max_parallel: int, address: str | None = None,
                 num_cpus_per_task: float = 1.0, num_cpus: int | None = None) -> None:
        super().__init__(max_parallel, max(1, int(num_cpus_per_task)))
        try:
            import ray
        except ImportError:
            raise ConfigError("executor=ray needs Ray: pip install 'spwrap[ray]' (or use "
                              "executor=local)") from None
        self._ray = ray
        self._started = not ray.is_initialized()
        if self._started:
            try:
                ray.init(address=address, num_cpus=num_cpus if address is None else None,
                         include_dashboard=False, log_to_driver=False,
                         configure_logging=False)
            except (ConnectionError, ValueError, RuntimeError) as exc:
                raise ConfigError(f"ray.address={address!r}: cannot reach a Ray cluster "
                                  f"({str(exc).splitlines()[0] if str(exc) else exc}); start "
                                  f"one with 'ray start --head' or leave ray.address unset") \
                    from None
        self._remote = ray.remote(num_cpus=num_cpus_per_task, max_retries=0)(call)

    def map(self, fn: Callable[[T], R], items: Sequence[T]) -> Iterator[tuple[int, R | TaskFailed]]:
        ray = self._ray
        queue = list(enumerate(items))[::-1]
        running: dict[Any, int] = {}
        while queue or running:
            while queue and len(running) < self.max_parallel:
                i, item = queue.pop()
                running[self._remote.remote(fn, item, self.threads)] = i
            done, _ = ray.wait(list(running), num_returns=1)
            for ref in done:
                i = running.pop(ref)
                try:
                    yield i, ray.get(ref)
                except ray.exceptions.RayError as exc:  # the worker died
                    yield i, TaskFailed(f"Ray task failed: {str(exc).splitlines()[0]}")

    def close(self) -> None:
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()


def make_executor(name: str = "local", max_parallel: int | None = None,
                  address: str | None = None, num_cpus_per_task: float = 1.0,
                  num_cpus: int | None = None) -> Executor:
    """The executor ``executor=<name>`` names.

    ``max_parallel`` defaults to the cores this machine has (``local``) or the cores Ray
    offers divided by ``num_cpus_per_task`` (``ray``). ``local`` with one task at a time runs
    in this process.
    """
    if name == "local":
        n = max_parallel or cpu_count()
        return SerialExecutor() if n == 1 else LocalExecutor(n)
    if name == "ray":
        ex = RayExecutor(max_parallel or 1, address, num_cpus_per_task, num_cpus)
        if max_parallel is None:
            total = ex._ray.cluster_resources().get("CPU", 1)
            ex.max_parallel = max(1, int(total // max(num_cpus_per_task, 1e-9)))
        return ex
    raise ConfigError(f"executor={name!r}: use executor=local (this machine, the default) or "
                      f"executor=ray")
