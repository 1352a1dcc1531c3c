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
raises comes back as a :class:`~spwrap.executors.tasks.TaskFailed` with a one-line message, so one failing task
never stops the others. At most ``max_parallel`` tasks are in flight; ``on_start(i)`` is
called as task ``i`` is handed to a worker and ``tick()`` about every ``every`` seconds
while tasks run (a progress display polls there).

Workers die with the driver: a local worker gets SIGKILL when the driver dies (Linux
``PR_SET_PDEATHSIG``, and a watchdog thread everywhere that exits when the worker is
orphaned); a Ray started here stops with its driver, and Ray ends the tasks of a driver that
died on a cluster. An interrupted driver (Ctrl-C, an exception) interrupts its workers
before it returns.

The modules: ``tasks`` (a task's call in a worker, :class:`~spwrap.executors.tasks.TaskFailed`,
the in-flight bookkeeping every pool shares, the in-process executor), ``local`` (spawned
processes, one per task or a reused pool) and ``ray_tasks`` (Ray, imported only when used);
:func:`make_executor` here picks one by name.

Example:
    >>> with make_executor("local", max_parallel=2) as ex:  # doctest: +SKIP
    ...     for i, result in ex.map(train_one, cells):
    ...         print(i, result)
"""

from __future__ import annotations

from typing import Literal

from spwrap.errors import ConfigError
from spwrap.executors.local import LocalExecutor, ProcessExecutor
from spwrap.executors.ray_tasks import RayCluster, RayExecutor
from spwrap.executors.tasks import Executor, SerialExecutor, cpu_count

ExecutorName = Literal["local", "ray"]


def make_executor(
    name: str = "local",
    max_parallel: int | None = None,
    ray: RayCluster | None = None,
    *,
    threads: int | None = None,
    fresh: bool = False,
) -> Executor:
    """The executor ``executor=<name>`` names (``ray``: on the Ray ``ray`` says).

    ``max_parallel`` defaults to the cores this machine has divided by ``threads`` (``local``)
    or the CPUs Ray offers divided by ``ray.num_cpus_per_task`` (``ray``). ``threads`` (torch
    threads per task) defaults to the cores divided by ``max_parallel`` (``local``) or
    ``ray.num_cpus_per_task`` (``ray``). ``fresh``: every task in a new process
    (:class:`ProcessExecutor`, Ray's ``max_calls=1``); otherwise ``local`` with one task at
    a time runs in this process and more reuse a pool of workers.
    """
    if name == "local":
        n = max_parallel or max(1, cpu_count() // (threads or 1))
        if fresh:
            return ProcessExecutor(n, threads)
        return SerialExecutor(threads) if n == 1 else LocalExecutor(n, threads)
    if name == "ray":
        cluster = ray or RayCluster()
        ex = RayExecutor(max_parallel or 1, cluster, threads, fresh)
        if max_parallel is None:
            total = ex._ray.cluster_resources().get("CPU", 1)
            ex.max_parallel = max(1, int(total // max(cluster.num_cpus_per_task, 1e-9)))
        return ex
    raise ConfigError(
        f"executor={name!r}: use executor=local (this machine, the default) or executor=ray"
    )
