"""Where independent pieces of work run: in this process, in local processes, or on Ray.

spwrap never schedules work itself: a sweep's runs, the learners of one phase and the
matches of a tournament are handed to an existing engine. ``executor=local`` (the default)
is :mod:`multiprocessing` over ``spawn``-ed processes on this machine and needs no server;
``executor=ray`` submits Ray tasks, to a Ray started on this machine or to a cluster
(``ray.address=auto``). Every task sets its torch threads, so parallel tasks do not
oversubscribe the cores (two OpenMP pools on two cores run ten times slower). The thread
count also changes a run's bits (torch's reductions and MKL's kernels split their work by
thread), so callers that need reproducible results fix ``threads``.

A task is a plain top-level function and its argument (pickled by the engine between the
driver and its own workers: this is the driver's data, never a run directory's). A task that
raises comes back as a :class:`TaskFailed` with a one-line message, so one failing task
never stops the others. At most ``max_parallel`` tasks are in flight; ``on_start(i)`` is
called as task ``i`` is handed to a worker and ``tick()`` about every ``every`` seconds
while tasks run (a progress display polls there).

Workers die with the driver: a local worker gets SIGKILL when the driver dies (Linux
``PR_SET_PDEATHSIG``, and a watchdog thread everywhere that exits when the worker is
orphaned); a Ray started here stops with its driver, and Ray ends the tasks of a driver that
died on a cluster. An interrupted driver (Ctrl-C, an exception) interrupts its workers
before it returns.

Example:
    >>> with make_executor("local", max_parallel=2) as ex:  # doctest: +SKIP
    ...     for i, result in ex.map(train_one, cells):
    ...         print(i, result)
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from multiprocessing.connection import Connection
from multiprocessing.connection import wait as wait_any
from typing import Any, Literal, Protocol, TypeVar

from spwrap.errors import ConfigError, SpwrapError
from spwrap.threads import one_blas_thread

T = TypeVar("T")
R = TypeVar("R")
ExecutorName = Literal["local", "ray"]
#: Thread-count variables of the numeric libraries, set in every worker.
THREAD_VARS = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
#: Seconds an interrupted worker gets to stop cleanly (release its run, close run.db).
GRACE_S = 10.0
_PR_SET_PDEATHSIG = 1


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
    except SpwrapError as exc:
        return TaskFailed(str(exc))
    except Exception as exc:
        first = str(exc).splitlines()[0] if str(exc) else ""
        return TaskFailed(f"{type(exc).__name__}: {first}".rstrip(": "), traceback.format_exc())


def die_with_parent(parent: int, pdeathsig: bool = True) -> None:
    """Make this worker process end when ``parent`` (the driver) dies, however it dies.

    ``pdeathsig``: also ask Linux for SIGKILL at the parent's death (``PR_SET_PDEATHSIG``;
    it fires when the parent *thread* that started this process ends, so only for
    processes started by a thread that lives as long as the driver). A watchdog thread
    exits the process within half a second of it being orphaned, on every platform.
    """
    if pdeathsig and sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
        except (OSError, AttributeError):  # pragma: no cover - no prctl
            pass

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)

    if os.getppid() != parent:  # the driver died before we got here
        os._exit(1)
    threading.Thread(target=watch, name="spwrap-die-with-parent", daemon=True).start()


def _task_process(
    conn: Connection,
    fn: Callable[[T], R],
    item: T,
    threads: int | None,
    parent: int,
    pdeathsig: bool,
) -> None:
    """The body of one task's process: run it, send the result back, exit."""
    die_with_parent(parent, pdeathsig)
    try:
        result = call(fn, item, threads)
    except KeyboardInterrupt:  # interrupted by the driver (or the terminal): stop quietly
        sys.exit(130)
    try:
        conn.send(result)
    except Exception as exc:
        conn.send(TaskFailed(f"the task's result could not be sent back: {exc}"))
    conn.close()


def _pool_init(parent: int) -> None:
    die_with_parent(parent, pdeathsig=False)  # pool workers may be started by other threads


def _stop(processes: Sequence[Any], grace: float = GRACE_S) -> None:
    """Interrupt live worker processes (SIGINT: the task stops cleanly), then kill the ones
    still alive after ``grace`` seconds. A worker killed mid-task loses only what a SIGKILL
    loses (a run keeps every committed phase)."""
    alive = [p for p in processes if p.is_alive()]
    deadline = time.monotonic() + min(2.0, grace)  # a Ctrl-C in a terminal reached them too
    for p in alive:
        p.join(max(0.0, deadline - time.monotonic()))
    alive = [p for p in alive if p.is_alive()]
    for p in alive:
        try:
            os.kill(p.pid, signal.SIGINT)
        except ProcessLookupError:
            pass
    deadline = time.monotonic() + grace
    for p in alive:
        p.join(max(0.0, deadline - time.monotonic()))
        if p.is_alive():
            p.kill()
            p.join(5)


def _exit_text(code: int | None) -> str:
    if code is not None and code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


class Executor(Protocol):
    """Runs ``fn`` over items, at most ``max_parallel`` at once."""

    name: str
    max_parallel: int
    threads: int | None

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


class _Ticker:
    """Calls ``tick`` at most every ``every`` seconds."""

    def __init__(self, tick: Callable[[], None] | None, every: float) -> None:
        self.tick, self.every, self.last = tick, every, time.monotonic()

    def __call__(self) -> None:
        if self.tick is not None and time.monotonic() - self.last >= self.every:
            self.tick()
            self.last = time.monotonic()


class SerialExecutor(_Base):
    """Every task in this process, one after another (``max_parallel=1``)."""

    name = "local"

    def __init__(self, threads: int | None = None) -> None:
        super().__init__(1, threads)

    def map(
        self,
        fn: Callable[[T], R],
        items: Sequence[T],
        *,
        on_start: Callable[[int], None] | None = None,
        tick: Callable[[], None] | None = None,
        every: float = 1.0,
    ) -> Iterator[tuple[int, R | TaskFailed]]:
        for i, item in enumerate(items):
            if on_start is not None:
                on_start(i)
            yield i, call(fn, item, self.threads)
            if tick is not None:
                tick()


class ProcessExecutor(_Base):
    """One fresh ``spawn``-ed process per task, ``max_parallel`` at a time (no server).

    A task shares nothing with the one before it (no module state, no memory held by a
    previous run), and a worker that dies (out of memory, killed) fails its own task only.
    The price is the interpreter and imports of each task (a few seconds with torch).
    """

    name = "local"

    def __init__(self, max_parallel: int, threads: int | None = None) -> None:
        super().__init__(max_parallel, threads or max(1, cpu_count() // max_parallel))
        self._ctx = multiprocessing.get_context("spawn")
        self._live: dict[int, Any] = {}  # pid -> process, of every map in flight

    def map(
        self,
        fn: Callable[[T], R],
        items: Sequence[T],
        *,
        on_start: Callable[[int], None] | None = None,
        tick: Callable[[], None] | None = None,
        every: float = 1.0,
    ) -> Iterator[tuple[int, R | TaskFailed]]:
        queue = deque(enumerate(items))
        running: dict[int, tuple[Any, Connection]] = {}
        ticker = _Ticker(tick, every)
        # PR_SET_PDEATHSIG follows the thread that starts a process: only the main thread
        # lives as long as the driver.
        pdeathsig = threading.current_thread() is threading.main_thread()
        try:
            while queue or running:
                while queue and len(running) < self.max_parallel:
                    i, item = queue.popleft()
                    recv, send = self._ctx.Pipe(duplex=False)
                    p = self._ctx.Process(
                        target=_task_process,
                        name=f"spwrap-task-{i}",
                        args=(send, fn, item, self.threads, os.getpid(), pdeathsig),
                    )
                    p.start()
                    send.close()
                    running[i] = (p, recv)
                    assert p.pid is not None  # set by start()
                    self._live[p.pid] = p
                    if on_start is not None:
                        on_start(i)
                waitables = [w for p, c in running.values() for w in (c, p.sentinel)]
                ready = set(wait_any(waitables, timeout=every))
                for i, (p, conn) in list(running.items()):
                    if conn not in ready and p.sentinel not in ready:
                        continue
                    result: Any = None
                    try:
                        if conn.poll():
                            result = conn.recv()
                    except (EOFError, OSError):
                        result = None
                    p.join(None if result is None else 30)
                    if p.is_alive():  # sent its result but does not exit: not our problem
                        p.kill()
                        p.join(5)
                    conn.close()
                    del running[i]
                    self._live.pop(p.pid, None)
                    if result is None:
                        result = TaskFailed(f"worker process died ({_exit_text(p.exitcode)})")
                    yield i, result
                ticker()
        finally:
            if running:
                _stop([p for p, _ in running.values()])
                for p, conn in running.values():
                    conn.close()
                    self._live.pop(p.pid, None)

    def close(self) -> None:
        """Stop the tasks of a map left unfinished (its generator never closed)."""
        if self._live:
            _stop(list(self._live.values()))
            self._live.clear()


class LocalExecutor(_Base):
    """A pool of ``spawn``-ed worker processes on this machine (no server), reused from one
    task to the next: for many short tasks (matches, learner phases).

    ``spawn`` rather than ``fork``: the driver may hold torch's thread pools and open
    SQLite connections, which a forked child must not inherit.
    """

    name = "local"

    def __init__(self, max_parallel: int, threads: int | None = None) -> None:
        super().__init__(max_parallel, threads or max(1, cpu_count() // max_parallel))
        self._pool = ProcessPoolExecutor(
            max_workers=max_parallel,
            mp_context=multiprocessing.get_context("spawn"),
            initializer=_pool_init,
            initargs=(os.getpid(),),
        )

    def map(
        self,
        fn: Callable[[T], R],
        items: Sequence[T],
        *,
        on_start: Callable[[int], None] | None = None,
        tick: Callable[[], None] | None = None,
        every: float = 1.0,
    ) -> Iterator[tuple[int, R | TaskFailed]]:
        queue = deque(enumerate(items))
        futures: dict[Any, int] = {}
        ticker = _Ticker(tick, every)
        completed = False
        try:
            while queue or futures:
                while queue and len(futures) < self.max_parallel:
                    i, item = queue.popleft()
                    futures[self._pool.submit(call, fn, item, self.threads)] = i
                    if on_start is not None:
                        on_start(i)
                done, _ = wait(list(futures), timeout=every, return_when=FIRST_COMPLETED)
                for fut in done:
                    i = futures.pop(fut)
                    exc = fut.exception()
                    if exc is not None:  # the worker process died (killed, out of memory)
                        yield i, TaskFailed(f"worker process died: {exc}")
                    else:
                        yield i, fut.result()
                ticker()
            completed = True
        finally:
            if not completed and futures:
                self.terminate()

    def terminate(self) -> None:
        """Stop now: cancel what has not started, interrupt and then kill the workers."""
        processes = list(getattr(self._pool, "_processes", {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        _stop(processes)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class RayExecutor(_Base):
    """Ray tasks: on a Ray started here (the default) or on a cluster (``address``).

    Args:
        max_parallel: tasks in flight at once (Ray queues the rest).
        address: ``None`` starts a local Ray for this command; ``"auto"`` or
            ``"ray://host:10001"`` joins a running cluster.
        num_cpus_per_task: CPUs Ray reserves for each task.
        num_cpus: CPUs of a local Ray started here (all cores by default).
        threads: torch threads of each task (default: ``num_cpus_per_task``).
        fresh: a new worker process for every task (Ray's ``max_calls=1``), as
            :class:`ProcessExecutor` does.
    """

    name = "ray"

    def __init__(
        self,
        max_parallel: int,
        address: str | None = None,
        num_cpus_per_task: float = 1.0,
        num_cpus: int | None = None,
        threads: int | None = None,
        fresh: bool = False,
    ) -> None:
        super().__init__(max_parallel, threads or max(1, int(num_cpus_per_task)))
        try:
            import ray
        except ImportError:
            raise ConfigError(
                "executor=ray needs Ray: pip install 'spwrap[ray]' (or use executor=local)"
            ) from None
        self._ray = ray
        self._started = not ray.is_initialized()
        if self._started:
            try:
                ray.init(
                    address=address,
                    num_cpus=num_cpus if address is None else None,
                    include_dashboard=False,
                    log_to_driver=False,
                    configure_logging=False,
                )
            except (ConnectionError, ValueError, RuntimeError) as exc:
                raise ConfigError(
                    f"ray.address={address!r}: cannot reach a Ray cluster "
                    f"({str(exc).splitlines()[0] if str(exc) else exc}); start "
                    f"one with 'ray start --head' or leave ray.address unset"
                ) from None
        options: dict[str, Any] = {"num_cpus": num_cpus_per_task, "max_retries": 0}
        if fresh:
            options["max_calls"] = 1
        self._remote: Any = ray.remote(**options)(call)

    def map(
        self,
        fn: Callable[[T], R],
        items: Sequence[T],
        *,
        on_start: Callable[[int], None] | None = None,
        tick: Callable[[], None] | None = None,
        every: float = 1.0,
    ) -> Iterator[tuple[int, R | TaskFailed]]:
        ray = self._ray
        queue = deque(enumerate(items))
        running: dict[Any, int] = {}
        ticker = _Ticker(tick, every)
        try:
            while queue or running:
                while queue and len(running) < self.max_parallel:
                    i, item = queue.popleft()
                    running[self._remote.remote(fn, item, self.threads)] = i
                    if on_start is not None:
                        on_start(i)
                done, _ = ray.wait(list(running), num_returns=1, timeout=every)
                for ref in done:
                    i = running.pop(ref)
                    try:
                        yield i, ray.get(ref)
                    except ray.exceptions.RayError as exc:  # the worker died
                        yield i, TaskFailed(f"Ray task failed: {str(exc).splitlines()[0]}")
                ticker()
        finally:
            for ref in running:  # interrupted: end the tasks still in flight
                try:
                    ray.cancel(ref, force=True)
                except Exception:
                    pass

    def close(self) -> None:
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()


def make_executor(
    name: str = "local",
    max_parallel: int | None = None,
    address: str | None = None,
    num_cpus_per_task: float = 1.0,
    num_cpus: int | None = None,
    *,
    threads: int | None = None,
    fresh: bool = False,
) -> Executor:
    """The executor ``executor=<name>`` names.

    ``max_parallel`` defaults to the cores this machine has divided by ``threads`` (``local``)
    or the CPUs Ray offers divided by ``num_cpus_per_task`` (``ray``). ``threads`` (torch
    threads per task) defaults to the cores divided by ``max_parallel`` (``local``) or
    ``num_cpus_per_task`` (``ray``). ``fresh``: every task in a new process
    (:class:`ProcessExecutor`, Ray's ``max_calls=1``); otherwise ``local`` with one task at
    a time runs in this process and more reuse a pool of workers.
    """
    if name == "local":
        n = max_parallel or max(1, cpu_count() // (threads or 1))
        if fresh:
            return ProcessExecutor(n, threads)
        return SerialExecutor(threads) if n == 1 else LocalExecutor(n, threads)
    if name == "ray":
        ex = RayExecutor(max_parallel or 1, address, num_cpus_per_task, num_cpus, threads, fresh)
        if max_parallel is None:
            total = ex._ray.cluster_resources().get("CPU", 1)
            ex.max_parallel = max(1, int(total // max(num_cpus_per_task, 1e-9)))
        return ex
    raise ConfigError(
        f"executor={name!r}: use executor=local (this machine, the default) or executor=ray"
    )
