"""``spwrap sweep``: a grid of ordinary runs, trained in parallel, resumable as a whole.

``spwrap sweep env=arena sampler=uniform,latest seed=0,1 rounds=20`` expands to four runs,
each a normal run directory ``SWEEP/<name>/`` (:mod:`spwrap.sweep.spec`: the grid syntax,
the names, ``sweep.yaml``). The driver (this module, in the ``spwrap sweep`` process):

1. builds and validates every run's config before anything starts (:mod:`spwrap.sweep.plan`):
   one bad value is one line and creates nothing;
2. looks at each run directory (:mod:`spwrap.sweep.runs`), the truth about a run
   (``status.json`` is only the driver's last word): a finished run (``run.db`` meta
   ``status`` ``complete``, its ``rounds`` the sweep's) is skipped, an interrupted one
   resumed, a missing one started;
3. hands the rest to an executor (:mod:`spwrap.executors`: one fresh process per run, or
   one Ray task per run on Ray's reused workers; ``threads`` torch threads each) and polls
   the run directories for progress (``run.db`` in reader mode, ``metrics.csv``): no
   messages between driver and workers;
4. keeps ``SWEEP/status.json`` (:mod:`spwrap.sweep.dir`: pending, running, done, failed
   with its one-line error, in use), written atomically, and ends with a summary and the
   grouped crosstest.

A failing run is reported and the others go on. A run another process still trains (its
``run.lock`` is held, e.g. by the worker of a driver that was killed) is "in use": not
touched, not failed; run the sweep again once that process ended. The driver holds
``SWEEP/sweep.lock``, so two drivers never drive one sweep.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from spwrap.config.schema import resolve
from spwrap.errors import RunLockedError, SpwrapError, sigterm_as_interrupt
from spwrap.executors import make_executor
from spwrap.executors.ray_tasks import RayCluster
from spwrap.executors.tasks import TaskFailed, cpu_count
from spwrap.sweep.dir import check_sweep_files, prepare_dir, write_status
from spwrap.sweep.plan import Cell, SweepPlan, plan_sweep
from spwrap.sweep.runs import RunRow, inspect_run, refresh
from spwrap.sweep.spec import Sweep, SweepSettings, load_sweep


@dataclass
class SweepResult:
    """The end of a sweep: every run's row and the grouped crosstest (or why none)."""

    dir: Path
    rows: list[RunRow]
    seconds: float
    crosstest: Any = None
    crosstest_note: str | None = None

    @property
    def failed(self) -> list[RunRow]:
        return [r for r in self.rows if r.status == "failed"]

    @property
    def in_use(self) -> list[RunRow]:
        return [r for r in self.rows if r.status == "in use"]

    @property
    def ok(self) -> bool:
        return all(r.status == "done" for r in self.rows)


class SweepDisplay(Protocol):
    """Receives the sweep's progress; the CLI shows it, the library default ignores it."""

    def start(self, sweep_dir: Path, rows: list[RunRow]) -> None: ...
    def update(self, rows: list[RunRow]) -> None: ...
    def run_ended(self, row: RunRow) -> None: ...
    def stop(self) -> None: ...


class SilentDisplay:
    def start(self, sweep_dir: Path, rows: list[RunRow]) -> None:
        pass

    def update(self, rows: list[RunRow]) -> None:
        pass

    def run_ended(self, row: RunRow) -> None:
        pass

    def stop(self) -> None:
        pass


# --- the task a worker runs -----------------------------------------------------------------
@dataclass(frozen=True)
class RunTask:
    """What a worker needs to train one run; it rebuilds everything else itself.

    ``config`` is the run's config tree (base and grid values, ``run_dir`` set) for a new
    run, ``None`` for a resume, which reads ``RUN/config.yaml`` and takes ``overrides``
    (``rounds=N check_finite=B``). A tree rather than ``key=value`` strings: a grid file's
    values are typed YAML (the string ``"1"``), which ``key=value`` cannot always say.
    """

    name: str
    run_dir: str
    config: dict[str, Any] | None
    overrides: tuple[str, ...]
    resume: bool


def train_run(task: RunTask) -> dict[str, Any]:
    """Train one run of a sweep to the end (the worker's task: top level, so it pickles).

    Returns ``{"status": "done", "summary": ..., "warnings": [...]}``, or ``{"status": "in
    use", "message": ...}`` when another process holds the run's lock. Anything else raises
    and comes back as a :class:`~spwrap.executors.tasks.TaskFailed`.
    """
    from spwrap.plugins.registry import get_registry
    from spwrap.training import launch

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        try:
            if task.resume:
                summary = launch.resume(task.run_dir, list(task.overrides))
            else:
                assert task.config is not None
                summary = launch.train(resolve(task.config, get_registry()))
        except RunLockedError as exc:
            return {"status": "in use", "message": str(exc)}
    notes = list(dict.fromkeys(str(w.message) for w in caught))
    return {"status": "done", "summary": summary, "warnings": notes}


# --- the driver -----------------------------------------------------------------------------
def _executor(settings: SweepSettings, n_tasks: int) -> Any:
    threads = settings.threads
    if settings.executor == "ray":
        cpus = settings.ray.num_cpus_per_run or float(threads)
        ray = RayCluster(settings.ray.address, cpus, settings.ray.num_cpus)
        return make_executor("ray", settings.max_parallel, ray, threads=threads, fresh=False)
    n = settings.max_parallel or max(1, cpu_count() // threads)
    return make_executor("local", min(n, max(1, n_tasks)), threads=threads, fresh=True)


def run_sweep(
    plan: SweepPlan,
    display: SweepDisplay | None = None,
    registry: Any = None,
    progress: Callable[[int, int], None] | None = None,
    poll: float = 1.0,
) -> SweepResult:
    """Train every run of ``plan`` that is not finished; return every run's row.

    A run that fails is in :attr:`SweepResult.failed` (the others went on); nothing is
    raised for it. ``progress`` gets the grouped crosstest's (episodes done, to play).
    """
    t0 = time.time()
    display = display or SilentDisplay()
    spec, cells = plan.spec, plan.cells
    rows = [RunRow(c.name, c.dir, c.cfg.raw.rounds, c.cfg.raw.steps_per_round) for c in cells]
    check_sweep_files(spec)  # no link among its files and run folders: before any read
    states = [inspect_run(c) for c in cells]  # read only: nothing is written yet
    executor = None
    if any(s in ("new", "resume") for s, _ in states):
        executor = _executor(plan.settings, sum(s in ("new", "resume") for s, _ in states))
    try:
        lock = prepare_dir(spec)
    except BaseException:
        if executor is not None:
            executor.close()
        raise
    todo: list[int] = []
    try:
        states = [inspect_run(c) for c in cells]  # under the lock this time
        for i, (row, (state, why)) in enumerate(zip(rows, states)):
            refresh(row)
            if state == "done":
                row.status = "done"
            elif state == "failed":
                row.status, row.error = "failed", why
            else:
                todo.append(i)
        write_status(spec, rows)  # a sweep that cannot keep its status.json says only that
        display.start(spec.dir, rows)
        for row in rows:
            if row.status != "pending":
                display.run_ended(row)
        if todo and executor is None:
            executor = _executor(plan.settings, len(todo))
        if todo:
            live_db = plan.settings.ray.address is None or plan.settings.executor != "ray"
            _drive(executor, cells, rows, todo, states, spec, display, poll, live_db)
        for row in rows:
            refresh(row)
        write_status(spec, rows)
    except BaseException:
        for row in rows:
            if row.status == "running":
                row.status, row.ended = "interrupted", time.time()
        try:
            write_status(spec, rows)
        except SpwrapError:  # the error that brought us here says more
            pass
        raise
    finally:
        display.stop()
        if executor is not None:
            executor.close()
        lock.release()
    result = SweepResult(spec.dir, rows, time.time() - t0)
    result.crosstest, result.crosstest_note = _crosstest(plan, rows, registry, progress)
    return result


def _drive(
    executor: Any,
    cells: Sequence[Cell],
    rows: list[RunRow],
    todo: list[int],
    states: Sequence[tuple[str, str | None]],
    spec: Sweep,
    display: SweepDisplay,
    poll: float,
    live_db: bool,
) -> None:
    tasks = []
    for i in todo:
        c, resume = cells[i], states[i][0] == "resume"
        raw = c.cfg.raw
        overrides = (f"rounds={raw.rounds}", f"check_finite={str(raw.check_finite).lower()}")
        tasks.append(
            RunTask(
                c.name,
                str(c.dir.absolute()),
                None if resume else c.tree,
                overrides if resume else (),
                resume,
            )
        )

    def started(j: int) -> None:
        row = rows[todo[j]]
        row.status, row.started = "running", time.time()
        write_status(spec, rows)
        display.update(rows)

    def tick() -> None:
        changed = False
        for row in rows:
            if row.status == "running":
                before = row.phases
                refresh(row, live_db)
                changed |= row.phases != before
        if changed:
            write_status(spec, rows)
        display.update(rows)

    results = executor.map(train_run, tasks, on_start=started, tick=tick, every=poll)
    try:
        for j, res in results:
            _ended(rows[todo[j]], res)
            write_status(spec, rows)
            display.run_ended(rows[todo[j]])
            display.update(rows)
    finally:
        results.close()  # an interrupt stops the workers now, not when the traceback goes


def _ended(row: RunRow, res: Any) -> None:
    """Record what a run's task returned."""
    row.ended = time.time()
    refresh(row)
    if isinstance(res, TaskFailed):
        row.status, row.error, row.traceback = "failed", res.message, res.traceback
    elif res.get("status") == "in use":
        row.status, row.error = "in use", res["message"]
    else:
        row.status, row.trained = "done", True
        row.warnings = list(res.get("warnings", []))


def _crosstest(
    plan: SweepPlan,
    rows: Sequence[RunRow],
    registry: Any,
    progress: Callable[[int, int], None] | None,
) -> tuple[Any, str | None]:
    """The grouped crosstest of the sweep's finished runs, saved to ``SWEEP/crosstest.json``
    by :func:`spwrap.evaluation.grouped.grouped_crosstest`; ``(None, why)`` when none."""
    # ==== the grouped crosstest over the sweep's runs (spwrap.evaluation.grouped) ====
    if not plan.settings.crosstest:
        return None, "crosstest=false"
    if sum(r.status == "done" for r in rows) < 2:
        return None, "fewer than 2 finished runs"
    try:
        from spwrap.evaluation.grouped import grouped_crosstest
    except ImportError:
        return None, "the grouped crosstest is not available in this spwrap"
    try:
        return grouped_crosstest(load_sweep(plan.spec.dir), (), registry, progress), None
    except SpwrapError as exc:
        return None, str(exc)


def sweep(
    args: Sequence[str] = (),
    config_file: str | Path | None = None,
    display: SweepDisplay | None = None,
    registry: Any = None,
    progress: Callable[[int, int], None] | None = None,
) -> SweepResult:
    """Plan, validate and run a sweep (``spwrap sweep ...``); see :func:`run_sweep`."""
    plan = plan_sweep(args, config_file, registry)
    with sigterm_as_interrupt():  # kill PID stops the sweep as Ctrl-C does
        return run_sweep(plan, display, registry, progress)
