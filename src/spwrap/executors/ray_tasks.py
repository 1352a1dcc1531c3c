"""``executor=ray``: Ray tasks, on a Ray started here or on a cluster (``ray.address=auto``).

Ray is imported when a :class:`RayExecutor` is made, never before: spwrap runs without it. A
Ray started here stops with its driver, and Ray ends the tasks of a driver that died on a
cluster; an interrupted ``map`` cancels the tasks still in flight.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

from spwrap.errors import ConfigError
from spwrap.executors.tasks import PoolExecutor, TaskFailed, call

T = TypeVar("T")
R = TypeVar("R")


class RayExecutor(PoolExecutor):
    """Ray tasks: on a Ray started here (the default) or on a cluster (``address``).

    Args:
        max_parallel: tasks in flight at once (Ray queues the rest).
        address: ``None`` starts a local Ray for this command; ``"auto"`` or
            ``"ray://host:10001"`` joins a running cluster.
        num_cpus_per_task: CPUs Ray reserves for each task.
        num_cpus: CPUs of a local Ray started here (all cores by default).
        threads: torch threads of each task (default: ``num_cpus_per_task``).
        fresh: a new worker process for every task (Ray's ``max_calls=1``), as
            :class:`~spwrap.executors.local.ProcessExecutor` does.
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
