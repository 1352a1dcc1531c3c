"""``executor=local``: ``spawn``-ed worker processes on this machine, no server.

:class:`ProcessExecutor` starts one fresh process per task (a sweep's runs);
:class:`LocalExecutor` keeps a pool of processes reused from one task to the next (matches,
learner phases). Both keep their tasks in flight with :func:`~spwrap.executors.tasks.in_flight`.

Workers die with the driver: a local worker gets SIGKILL when the driver dies (Linux
``PR_SET_PDEATHSIG``, and a watchdog thread everywhere that exits when the worker is
orphaned). An interrupted driver (Ctrl-C, an exception) interrupts its workers before it
returns.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from multiprocessing.connection import Connection
from multiprocessing.connection import wait as wait_any
from typing import Any, TypeVar

from spwrap.executors.tasks import Executor, TaskFailed, call, cpu_count

T = TypeVar("T")
R = TypeVar("R")
#: Seconds an interrupted worker gets to stop cleanly (release its run, close run.db).
GRACE_S = 10.0
_PR_SET_PDEATHSIG = 1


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
    signal.signal(signal.SIGINT, signal.default_int_handler)  # ignored while it started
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


class ProcessExecutor(Executor):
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

    def submit(self, fn: Callable[[Any], Any], i: int, item: Any) -> tuple[Any, Connection]:
        # PR_SET_PDEATHSIG follows the thread that starts a process: only the main thread
        # lives as long as the driver.
        pdeathsig = threading.current_thread() is threading.main_thread()
        recv, send = self._ctx.Pipe(duplex=False)
        p = self._ctx.Process(
            target=_task_process,
            name=f"spwrap-task-{i}",
            args=(send, fn, item, self.threads, os.getpid(), pdeathsig),
        )
        # The worker starts with SIGINT ignored (inherited across exec) and takes it again
        # once its task begins: an interrupt while it still imports would print a
        # traceback of the imports; it is stopped as any worker (after GRACE_S, killed).
        main = threading.current_thread() is threading.main_thread()
        old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        try:
            p.start()
        finally:
            if old is not None:
                signal.signal(signal.SIGINT, old)
        send.close()
        assert p.pid is not None  # set by start()
        self._live[p.pid] = p
        return p, recv

    def finished(
        self, running: list[tuple[Any, Connection]], timeout: float
    ) -> list[tuple[Any, Connection]]:
        waitables = [w for p, c in running for w in (c, p.sentinel)]
        ready = set(wait_any(waitables, timeout=timeout))
        return [(p, c) for p, c in running if c in ready or p.sentinel in ready]

    def collect(self, task: tuple[Any, Connection]) -> Any:
        p, conn = task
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
        self._live.pop(p.pid, None)
        if result is None:
            result = TaskFailed(f"worker process died ({_exit_text(p.exitcode)})")
        return result

    def stop(self, running: list[tuple[Any, Connection]]) -> None:
        _stop([p for p, _ in running])
        for p, conn in running:
            conn.close()
            self._live.pop(p.pid, None)

    def close(self) -> None:
        """Stop the tasks of a map left unfinished (its generator never closed)."""
        if self._live:
            _stop(list(self._live.values()))
            self._live.clear()


class LocalExecutor(Executor):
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

    def submit(self, fn: Callable[[Any], Any], i: int, item: Any) -> Any:
        return self._pool.submit(call, fn, item, self.threads)

    def finished(self, futures: list[Any], timeout: float) -> Iterable[Any]:
        done, _ = wait(futures, timeout=timeout, return_when=FIRST_COMPLETED)
        return done

    def collect(self, fut: Any) -> Any:
        exc = fut.exception()
        if exc is not None:  # the worker process died (killed, out of memory)
            return TaskFailed(f"worker process died: {exc}")
        return fut.result()

    def stop(self, futures: list[Any]) -> None:
        self.terminate()

    def terminate(self) -> None:
        """Stop now: cancel what has not started, interrupt and then kill the workers."""
        processes = list(getattr(self._pool, "_processes", {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        _stop(processes)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)
