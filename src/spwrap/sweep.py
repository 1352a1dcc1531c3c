"""``spwrap sweep``: a grid of ordinary runs, trained in parallel, resumable as a whole.

``spwrap sweep env=arena sampler=uniform,latest seed=0,1 rounds=20`` expands to four runs,
each a normal run directory ``SWEEP/<name>/`` (:mod:`spwrap.sweep_spec`: the grid syntax,
the names, ``sweep.yaml``). The driver (this module, in the ``spwrap sweep`` process):

1. builds and validates every run's config before anything starts (:mod:`spwrap.sweep_plan`):
   one bad value is one line and creates nothing;
2. looks at each run directory, the truth about a run (``status.json`` is only the
   driver's last word): a finished run (``run.db`` meta ``status`` ``complete``, its
   ``rounds`` the sweep's) is skipped, an interrupted one resumed, a missing one started;
3. hands the rest to an executor (:mod:`spwrap.executors`: one fresh process per run, or
   one Ray task per run on Ray's reused workers; ``threads`` torch threads each) and polls the run directories for progress
   (``run.db`` in reader mode, ``metrics.csv``): no messages between driver and workers;
4. keeps ``SWEEP/status.json`` (pending, running, done, failed with its one-line error,
   in use), written atomically, and ends with a summary and the grouped crosstest.

A failing run is reported and the others go on. A run another process still trains (its
``run.lock`` is held, e.g. by the worker of a driver that was killed) is "in use": not
touched, not failed; run the sweep again once that process ended. The driver holds
``SWEEP/sweep.lock``, so two drivers never drive one sweep.
"""

from __future__ import annotations

import csv
import fcntl
import json
import os
import sqlite3
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol

from spwrap.config import dump_yaml, flatten, load_file, resolve, run_identity
from spwrap.errors import RunLockedError, RunStateError, SpwrapError
from spwrap.executors import make_executor
from spwrap.executors.tasks import TaskFailed, cpu_count
from spwrap.storage.archive import atomic_write, utc_now
from spwrap.storage.store import RunStore
from spwrap.sweep_plan import Cell, SweepPlan, check_same_sweep, plan_sweep
from spwrap.sweep_spec import SWEEP_FILE, Sweep, SweepSettings, is_sweep, load_sweep

STATUS_FILE = "status.json"
LOCK_FILE = "sweep.lock"
Status = Literal["pending", "running", "done", "failed", "in use", "interrupted"]


@dataclass
class RunRow:
    """What the driver knows about one run (one row of the progress table)."""

    name: str
    dir: Path
    rounds: int
    steps_per_round: int
    status: Status = "pending"
    error: str | None = None
    trained: bool = False
    started: float | None = None
    ended: float | None = None
    round: int = 0
    phases: int = 0
    versions: int = 0
    episodes: int = 0
    win_rates: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    traceback: str = ""  # of an unexpected error (not a SpwrapError), for status.json

    @property
    def steps(self) -> int:
        """Learner timesteps of the committed phases."""
        return self.phases * self.steps_per_round

    @property
    def elapsed(self) -> float | None:
        if self.started is None:
            return None
        return (self.ended or time.time()) - self.started

    def as_dict(self) -> dict[str, Any]:
        return {
            "status": self.status,
            "error": self.error,
            "trained": self.trained,
            "round": self.round,
            "rounds": self.rounds,
            "steps": self.steps,
            "elapsed": None if self.elapsed is None else round(self.elapsed, 1),
            "win_rates": self.win_rates,
            **({"traceback": self.traceback} if self.traceback else {}),
        }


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
    from spwrap import api
    from spwrap.registry import get_registry

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("default")
        try:
            if task.resume:
                summary = api.resume(task.run_dir, list(task.overrides))
            else:
                assert task.config is not None
                summary = api.run(resolve(task.config, get_registry()))
        except RunLockedError as exc:
            return {"status": "in use", "message": str(exc)}
    notes = list(dict.fromkeys(str(w.message) for w in caught))
    return {"status": "done", "summary": summary, "warnings": notes}


# --- reading the run directories ------------------------------------------------------------
def inspect_run(cell: Cell) -> tuple[Literal["new", "resume", "done", "failed"], str | None]:
    """What a run directory needs, read without changing it: ``new`` (no ``run.db``),
    ``resume``, ``done`` (complete with the sweep's rounds), or ``failed`` with why."""
    db = cell.dir / "run.db"
    if not db.exists():
        return "new", None
    try:
        store = RunStore.reader(db, busy_timeout=10.0)
        try:
            status = store.meta("status")
            stored = store.meta("config")
        finally:
            store.close()
        rounds = load_file(cell.dir / "config.yaml").get("rounds")
    except SpwrapError as exc:
        return "failed", str(exc)
    except sqlite3.Error as exc:
        return "failed", f"cannot read {db}: {exc}"
    if isinstance(stored, Mapping):
        a, b = flatten(stored), flatten(run_identity(cell.cfg))
        keys = sorted(k for k in a if k not in b or a[k] != b[k])
        if keys:
            shown = "; ".join(f"{k}: {a[k]} -> {b.get(k, '(unset)')}" for k in keys[:3])
            return "failed", (
                f"{cell.dir} holds another run than the sweep's {cell.name} "
                f"({shown}); move it away, or choose another sweep_dir="
            )
    wanted = cell.cfg.raw.rounds
    if isinstance(rounds, int) and rounds > wanted:
        return "failed", (f"{cell.dir} has {rounds} rounds, more than the sweep's rounds={wanted}")
    if status == "complete" and rounds == wanted:
        return "done", None
    return "resume", None


def _metrics(metrics: Path) -> list[tuple[int, str, float]]:
    """``(round, team, win rate)`` of every complete row of ``metrics.csv`` (one a phase)."""
    try:
        with open(metrics, newline="") as f:
            rows = list(csv.DictReader(f))
    except OSError:
        return []
    parsed = []
    for r in rows:  # the last line may be half written
        try:
            parsed.append((int(r["round"]), str(r["team"]), float(r["win_rate"])))
        except (KeyError, TypeError, ValueError):
            continue
    return parsed


def last_win_rates(parsed: Sequence[tuple[int, str, float]]) -> dict[str, float]:
    """Each team's win rate in the last round of ``metrics.csv`` rows (mean over
    populations)."""
    if not parsed:
        return {}
    last = max(p[0] for p in parsed)
    teams: dict[str, list[float]] = {}
    for rnd, team, wr in parsed:
        if rnd == last:
            teams.setdefault(team, []).append(wr)
    return {t: sum(v) / len(v) for t, v in teams.items()}


def refresh(row: RunRow, live_db: bool = True) -> None:
    """Read a run's progress from its directory: ``run.db`` in reader mode (never blocks a
    writer) and ``metrics.csv``. ``live_db=False`` (a cluster, where the run's writer may be
    another host: SQLite's WAL mode works only between processes of one host, so a network
    filesystem must not carry a live run.db to a reader) counts the phases in
    ``metrics.csv`` only, a plain file the trainer appends to after each commit."""
    parsed = _metrics(row.dir / "metrics.csv")
    row.win_rates = last_win_rates(parsed)
    if not live_db:
        row.phases = len(parsed)
        row.round = max((p[0] for p in parsed), default=-1) + 1
        return
    db = row.dir / "run.db"
    if not db.is_file():
        return
    try:
        store = RunStore.reader(db, busy_timeout=2.0)
        try:
            conn = store.conn
            n, last = conn.execute(
                "SELECT count(*), max(round) FROM phases WHERE seq > 0"
            ).fetchone()
            row.versions = conn.execute("SELECT count(*) FROM versions").fetchone()[0]
            row.episodes = conn.execute("SELECT count(*) FROM episodes").fetchone()[0]
        finally:
            store.close()
    except (SpwrapError, sqlite3.Error):
        return
    row.phases = int(n)
    row.round = 0 if last is None else int(last) + 1


# --- the driver -----------------------------------------------------------------------------
class SweepLock:
    """``SWEEP/sweep.lock``: one driver per sweep (freed by the kernel when it dies)."""

    def __init__(self, sweep_dir: Path) -> None:
        self.path = sweep_dir / LOCK_FILE
        self._fd: int | None = None

    def acquire(self) -> None:
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            try:
                holder = json.loads(os.pread(fd, 4096, 0) or b"{}")
            except ValueError:
                holder = {}
            os.close(fd)
            who = f"pid {holder.get('pid', '?')} since {holder.get('since', '?')}"
            raise RunLockedError(
                f"sweep {self.path.parent} is driven by {who} (another "
                f"spwrap sweep); wait for it to finish, or stop it"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps({"pid": os.getpid(), "since": utc_now()}).encode(), 0)
        self._fd = fd

    def release(self) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None


def _write_status(spec: Sweep, rows: Sequence[RunRow]) -> None:
    data = {
        "sweep": str(spec.dir),
        "driver_pid": os.getpid(),
        "updated_at": utc_now(),
        "runs": {r.name: r.as_dict() for r in rows},
    }
    atomic_write(spec.dir / STATUS_FILE, (json.dumps(data, indent=1) + "\n").encode())


def _prepare_dir(spec: Sweep) -> SweepLock:
    """Create ``SWEEP``, take its lock, (re)write ``sweep.yaml``."""
    d = spec.dir
    if d.exists() and not is_sweep(d):
        if not d.is_dir():
            raise RunStateError(f"sweep_dir={d} is a file; choose a folder")
        ours = {LOCK_FILE, STATUS_FILE, *(r.name for r in spec.runs)}  # adopted runs
        other = [p.name for p in d.iterdir() if p.name not in ours and not p.name.startswith(".")]
        if other:
            raise RunStateError(
                f"sweep_dir={d} is not a sweep (no {SWEEP_FILE}) and not "
                f"empty ({other[0]}, ...); choose another sweep_dir="
            )
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunStateError(f"cannot create sweep_dir={d}: {exc.strerror}") from None
    lock = SweepLock(d)
    lock.acquire()
    try:
        if is_sweep(d):  # again, under the lock
            check_same_sweep(load_sweep(d), spec)
        text = yaml_text(spec)
        path = d / SWEEP_FILE
        if not path.is_file() or path.read_text(encoding="utf-8") != text:
            atomic_write(path, text.encode())
    except BaseException:
        lock.release()
        raise
    return lock


def yaml_text(spec: Sweep) -> str:
    """``sweep.yaml`` of a sweep (plain YAML; ``load_sweep`` reads it back)."""
    return dump_yaml(spec.as_dict())


def _executor(settings: SweepSettings, n_tasks: int) -> Any:
    threads = settings.threads
    if settings.executor == "ray":
        cpus = settings.ray.num_cpus_per_run or float(threads)
        return make_executor(
            "ray",
            settings.max_parallel,
            settings.ray.address,
            cpus,
            settings.ray.num_cpus,
            threads=threads,
            fresh=False,
        )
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
    states = [inspect_run(c) for c in cells]  # read only: nothing is written yet
    executor = None
    if any(s in ("new", "resume") for s, _ in states):
        executor = _executor(plan.settings, sum(s in ("new", "resume") for s, _ in states))
    try:
        lock = _prepare_dir(spec)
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
        display.start(spec.dir, rows)
        for row in rows:
            if row.status != "pending":
                display.run_ended(row)
        _write_status(spec, rows)
        if todo and executor is None:
            executor = _executor(plan.settings, len(todo))
        if todo:
            live_db = plan.settings.ray.address is None or plan.settings.executor != "ray"
            _drive(executor, cells, rows, todo, states, spec, display, poll, live_db)
        for row in rows:
            refresh(row)
        _write_status(spec, rows)
    except BaseException:
        for row in rows:
            if row.status == "running":
                row.status, row.ended = "interrupted", time.time()
        try:
            _write_status(spec, rows)
        except OSError:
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
        _write_status(spec, rows)
        display.update(rows)

    def tick() -> None:
        changed = False
        for row in rows:
            if row.status == "running":
                before = row.phases
                refresh(row, live_db)
                changed |= row.phases != before
        if changed:
            _write_status(spec, rows)
        display.update(rows)

    results = executor.map(train_run, tasks, on_start=started, tick=tick, every=poll)
    try:
        for j, res in results:
            _ended(rows[todo[j]], res)
            _write_status(spec, rows)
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
    return run_sweep(plan, display, registry, progress)
