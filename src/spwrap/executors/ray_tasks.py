"""``executor=ray``: Ray tasks, on a Ray started here or on a cluster (``ray.address=auto``).

Ray is imported when a :class:`RayExecutor` is made, never before: spwrap runs without it. A
Ray started here stops with its driver, and Ray ends the tasks of a driver that died on a
cluster; an interrupted ``map`` cancels the tasks still in flight.
"""

from __future__ import annotations

import socket
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from spwrap.errors import ConfigError
from spwrap.executors.tasks import Executor, TaskFailed, call

T = TypeVar("T")
R = TypeVar("R")


@dataclass(frozen=True)
class RayCluster:
    """Which Ray runs the tasks and what each task reserves (``ray.*`` of a config).

    Args:
        address: ``None`` starts a local Ray for this command; ``"auto"`` or
            ``"ray://host:10001"`` joins a running cluster.
        num_cpus_per_task: CPUs Ray reserves for each task.
        num_cpus: CPUs of a local Ray started here (all cores by default).
    """

    address: str | None = None
    num_cpus_per_task: float = 1.0
    num_cpus: int | None = None


class RayExecutor(Executor):
    """Ray tasks: on a Ray started here (the default) or on a cluster (``cluster.address``).

    Args:
        max_parallel: tasks in flight at once (Ray queues the rest).
        cluster: the Ray and the CPUs of a task.
        threads: torch threads of each task (default: ``cluster.num_cpus_per_task``).
        fresh: a new worker process for every task (Ray's ``max_calls=1``), as
            :class:`~spwrap.executors.local.ProcessExecutor` does.
    """

    name = "ray"

    def __init__(
        self,
        max_parallel: int,
        cluster: RayCluster = RayCluster(),
        threads: int | None = None,
        fresh: bool = False,
    ) -> None:
        address, num_cpus_per_task = cluster.address, cluster.num_cpus_per_task
        super().__init__(max_parallel, threads or max(1, int(num_cpus_per_task)))
        try:
            import ray
        except ImportError:
            raise ConfigError(
                "executor=ray needs Ray: pip install 'spwrap[ray]' (or use executor=local)"
            ) from None
        self._ray = ray
        self._started = not ray.is_initialized()
        if self._started and address is not None:
            check_reachable(address)  # ray.init would retry an unreachable one for minutes
        if self._started:
            try:
                ray.init(
                    address=address,
                    num_cpus=cluster.num_cpus if address is None else None,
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
        try:
            check_feasible(ray, num_cpus_per_task)  # a task Ray can never place waits forever
        except BaseException:
            self.close()
            raise
        options: dict[str, Any] = {"num_cpus": num_cpus_per_task, "max_retries": 0}
        if fresh:
            options["max_calls"] = 1
        self._remote: Any = ray.remote(**options)(call)

    def submit(self, fn: Callable[[Any], Any], i: int, item: Any) -> Any:
        return self._remote.remote(fn, item, self.threads)

    def finished(self, refs: list[Any], timeout: float) -> list[Any]:
        done, _ = self._ray.wait(refs, num_returns=1, timeout=timeout)
        return list(done)

    def collect(self, ref: Any) -> Any:
        try:
            return self._ray.get(ref)
        except self._ray.exceptions.RayError as exc:  # the worker died
            return TaskFailed(f"Ray task failed: {str(exc).splitlines()[0]}")

    def stop(self, refs: list[Any]) -> None:
        for ref in refs:  # interrupted: end the tasks still in flight
            try:
                self._ray.cancel(ref, force=True)
            except Exception:
                pass

    def close(self) -> None:
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()


#: Seconds to wait for a TCP connection to a Ray cluster's address before giving up.
CONNECT_TIMEOUT = 5.0


def check_reachable(address: str, timeout: float = CONNECT_TIMEOUT) -> None:
    """Refuse a ``host:port`` (or ``ray://host:port``) address where nothing answers, within
    ``timeout`` seconds (``auto`` is found by Ray itself, at once).

    Raises:
        ConfigError: nothing listens there, or the port is not a number.
    """
    if address == "auto" or address == "local":
        return
    hostport = address.removeprefix("ray://")
    host, sep, port = hostport.rpartition(":")
    if not sep or not host:
        return  # no port to try: Ray says what it makes of it
    if not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(
            f"ray.address={address!r}: the port {port!r} is not a number 1..65535; give "
            f"host:port (127.0.0.1:6379), ray://host:10001 or auto"
        )
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as exc:
        why = exc.strerror or ("timed out" if isinstance(exc, TimeoutError) else str(exc))
        raise ConfigError(
            f"ray.address={address!r}: cannot reach a Ray cluster there ({why}, waited at "
            f"most {timeout:g} s); start one with 'ray start --head' or leave ray.address unset"
        ) from None


def check_feasible(ray: Any, num_cpus_per_task: float) -> None:
    """Refuse tasks that need more CPUs than the whole Ray cluster has: Ray would queue them
    for ever.

    Raises:
        ConfigError: one line with both numbers and the keys to change.
    """
    have = float(ray.cluster_resources().get("CPU", 0))
    if num_cpus_per_task > have:
        raise ConfigError(
            f"ray.num_cpus_per_run={num_cpus_per_task:g} is more than the {have:g} CPUs of "
            f"the Ray cluster: no run could ever start; lower ray.num_cpus_per_run (or "
            f"threads=, its default), or raise ray.num_cpus"
        )
