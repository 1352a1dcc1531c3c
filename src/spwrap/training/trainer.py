"""The alternating self-play loop: the run's one writer.

For each round, for each team in ``team_order``, for each population: train
``steps_per_round`` learner timesteps against opponents drawn from the archive, save
``save_every`` versions, and commit the phase (episodes, picks, sampler state, learner
checkpoint) in one transaction. A killed run resumes after its last committed phase.

The parts, each in :mod:`spwrap.training`: :mod:`~spwrap.training.seats` (what a run is made
of, and its seats: one learner each), :mod:`~spwrap.training.phase` (one learner's phase,
here or on a worker), :mod:`~spwrap.training.schedule` (the phases in order, grouped, and
where they run), :mod:`~spwrap.training.ledger` (what the run has committed, and committing
a phase) and :mod:`~spwrap.storage.run_writer` (the directory: lock, store, cleaning after a
kill, logs). The :class:`Trainer` here builds the seats, hands each phase to
:func:`~spwrap.training.phase.train_phase` (in this process, or on workers for the P phases
of one team in one round) and commits the results in population order: the run is bit for
bit the one ``executor=null`` trains in this process, one phase after another. Learners are
used only through the :class:`~spwrap.plugins.backend.Learner` protocol.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import sqlite3
import time
from collections.abc import Callable, Iterator
from typing import Any, Protocol

from spwrap.config.schema import ResolvedConfig
from spwrap.errors import RunStateError
from spwrap.evaluation.ratings.elo import OnlineElo
from spwrap.executors.tasks import TaskFailed
from spwrap.storage.archive import Archive
from spwrap.storage.run_writer import METRIC_FIELDS, RunDirectory
from spwrap.storage.store import RunStore
from spwrap.threads import one_blas_thread
from spwrap.training import online_gauntlet
from spwrap.training.ledger import Ledger
from spwrap.training.phase import (
    PhaseResult,
    PhaseTask,
    run_phase_task,
    train_phase,
)
from spwrap.training.schedule import (
    InProcess,
    Phase,
    Schedule,
    check_workers_resolve,
    open_executor,
    uses_workers,
)
from spwrap.training.seats import RunParts, Seat

__all__ = ["METRIC_FIELDS", "InProcess", "Reporter", "SilentReporter", "Trainer"]


class Reporter(Protocol):
    """Receives progress; the CLI shows it with rich, the library default ignores it."""

    def start(self, total_steps: int, done_steps: int) -> None: ...
    def advance(self, steps: int, description: str) -> None: ...
    def phase_done(self, metrics: dict[str, Any]) -> None: ...
    def stop(self) -> None: ...


class SilentReporter:
    def start(self, total_steps: int, done_steps: int) -> None:
        pass

    def advance(self, steps: int, description: str) -> None:
        pass

    def phase_done(self, metrics: dict[str, Any]) -> None:
        pass

    def stop(self) -> None:
        pass


class Trainer(RunParts):
    """Builds every seat of a run and trains them in turn.

    Args:
        cfg: the resolved config.
        reporter: where progress goes.
        resume: continue the run in ``cfg.run_dir`` instead of starting one.
    """

    def __init__(
        self, cfg: ResolvedConfig, reporter: Reporter | None = None, resume: bool = False
    ) -> None:
        self.reporter = reporter or SilentReporter()
        self.resuming = resume
        super().__init__(cfg)
        if uses_workers(cfg.raw, self.population_size):
            check_workers_resolve(cfg)  # before the run directory is touched
        if cfg.raw.eval_every is not None:
            check_workers_resolve(cfg, "eval_every: the gauntlet opens the run as evaluation does")
        if cfg.raw.export == "onnx":
            from spwrap.policies.export import require_onnx

            require_onnx("export=onnx")  # before the run directory is touched
        self.dir = RunDirectory(cfg, resume)
        self.store = self.dir.open()  # takes the lock
        self.archive = Archive(self.run_dir, self.store, cache_size=self.raw.opponent_cache)
        self.seats: dict[tuple[str, int], Seat] = {}
        self.elo = OnlineElo(k=self.raw.elo_k)
        self.ledger = Ledger(self.store, self.archive, self.elo, self.raw.steps_per_round)

    @property
    def schedule(self) -> Schedule:
        """The run's phases, in order."""
        return Schedule(self.raw.rounds, tuple(self.team_order), self.population_size)

    # --- setup --------------------------------------------------------------------------
    def build(
        self,
        checkpoints: dict[str, str] | None = None,
        hashes: dict[str, dict[str, str]] | None = None,
    ) -> None:
        """Create the env copies, opponent pools and learners of every (team, population).

        Args:
            checkpoints: ``"<team>-p<pop>"`` -> learner checkpoint (relative to the run) to
                load instead of making new learners (resume).
            hashes: ``"<team>-p<pop>"`` -> {file relative to the run: sha256} of every file
                of that checkpoint, as the phase state recorded them; each file is checked
                before it is read.
        """
        self._check_memory()
        for team in self.team_order:
            for pop in range(self.population_size):
                name = f"{team}-p{pop}"
                seat = self.make_seat(
                    self.archive,
                    team,
                    pop,
                    None if checkpoints is None else checkpoints[name],
                    None if checkpoints is None else (hashes or {}).get(name),
                )
                seat.pool.win_stats = self.ledger.win_stats(team, pop)
                self.seats[(team, pop)] = seat

    def _check_memory(self) -> None:
        """Refuse a run whose buffers cannot fit in memory, before anything is allocated."""
        from spwrap.training.memory import check_memory

        probe = self.make_env()
        try:
            obs = {t: probe.observation_space(a[0]).shape for t, a in self.teams.items()}
            act = {t: probe.action_space(a[0]).shape for t, a in self.teams.items()}
        finally:
            probe.close()
        check_memory(self.cfg, obs, act, {t: len(a) for t, a in self.teams.items()})

    def _start(self, in_process: bool = True) -> int:
        """Build every seat, from the last committed phase when resuming; return the
        number of phases done. Each learner's checkpoint is loaded (and so checked) here;
        when phases run on workers the seats are then let go."""
        state = self.dir.resume_point(self.store, self.archive) if self.resuming else None
        if state is None:  # a new run, or one killed before its first committed phase
            self.build()
            self.ledger.commit_initial(self.seats.values(), self.checkpoint)
            done = 0
        else:
            self.build(state["learners"], state.get("learner_files"))
            # build checked every file against these before loading it
            self.ledger.restore(state, [s.name for s in self.seats.values()])
            for seat in self.seats.values():
                seat.pool.load_state_dict(state["pools"][seat.name])
            self.archive.discard_orphans()  # files of a phase never committed
            self.store.set_meta("status", "running")
            self._catch_up_gauntlets()
            self.dir.rebuild_metrics(self.store)
            done = int(state["seq"])
        for seat in self.seats.values():
            self.ledger.track(seat)
        if not in_process:
            self._release_seats()
        return done

    def _release_seats(self) -> None:
        seats, self.seats = self.seats, {}
        for seat in seats.values():
            seat.close()

    # --- the loop -----------------------------------------------------------------------
    def n_phases(self) -> int:
        return len(self.schedule)

    def phases(self, start: int = 0) -> Iterator[tuple[int, str, int]]:
        """(round, team, population) of every phase from index ``start``, made lazily."""
        return self.schedule.phases(start)

    def batches(self, start: int = 0) -> Iterator[list[Phase]]:
        """See :meth:`Schedule.batches <spwrap.training.schedule.Schedule.batches>`."""
        return self.schedule.batches(start)

    def run(self) -> dict[str, Any]:
        """Train every phase not yet committed; return the run's summary.

        A full disk ends it with one line (what is kept, what to do), like any fault.
        """
        try:
            return self._run()
        except OSError as exc:
            if exc.errno not in (errno.ENOSPC, errno.EDQUOT):
                raise
            raise self._disk_full(exc.filename) from None
        except sqlite3.OperationalError as exc:
            if "full" not in str(exc):
                raise
            raise self._disk_full(self.run_dir / "run.db") from None

    def _disk_full(self, where: Any) -> RunStateError:
        if not (self.run_dir / "run.db").exists():  # a new run, removed by _abandon
            return RunStateError(
                f"disk full while writing {where or self.run_dir}: the new "
                f"run was removed; free some space and start it again"
            )
        return RunStateError(
            f"disk full while writing {where or self.run_dir}: the run keeps "
            f"every phase committed before; free some space and continue "
            f"with spwrap resume {self.run_dir}"
        )

    def _run(self) -> dict[str, Any]:
        self._restore_threads: list[Callable[[], None]] = []
        try:
            with one_blas_thread():  # numpy's BLAS pool would spin against the learners'
                return self._run_phases()
        finally:
            for fn in self._restore_threads:
                fn()

    def _run_phases(self) -> dict[str, Any]:
        t0 = time.time()
        executor = None
        try:  # the backends' threads: the weights depend on them (a refusal abandons the run)
            self._restore_threads.append(self.set_threads())
            executor = open_executor(self.raw, self.population_size)
            done = self._start(in_process=getattr(executor, "in_process", False))
        except BaseException:
            if executor is not None:
                executor.close()
            if self.resuming:
                self.close()  # the run stays as it was: resume it once the fault is fixed
            else:
                self._abandon()
            raise
        if self.resuming:  # rounds= may have changed: config.yaml says what the run is now
            self.dir.write_config()
        n = self.n_phases()
        self.reporter.start(n * self.raw.steps_per_round, min(done, n) * self.raw.steps_per_round)
        try:
            for batch in self.batches(done):
                self._run_batch(executor, batch)
            self.store.set_meta("status", "complete")
        finally:
            try:
                executor.close()
            finally:
                self.reporter.stop()
                self.close()
        summary = self.summary(time.time() - t0)
        if self.raw.export == "onnx":  # the run is complete: each team's last version
            from spwrap.policies.export import export

            written = export(self.run_dir)  # opened as spwrap export opens it
            summary["export"] = {m.team: str(m.path) for m in written}
        return summary

    def _task(self, seq: int, rnd: int, team: str, pop: int, in_process: bool) -> PhaseTask:
        name = f"{team}-p{pop}"
        config = self.cfg.as_dict()
        config["run_dir"] = str(self.run_dir.resolve())
        task = PhaseTask(
            str(self.run_dir.resolve()),
            str(self.run_dir),
            json.loads(json.dumps(config)),
            seq,
            rnd,
            team,
            pop,
            self.ledger.checkpoints[name],
            dict(self.ledger.files[name]),
            self.ledger.pools[name],
            self.ledger.win[name],
        )
        if in_process:
            desc = f"round {rnd + 1}/{self.raw.rounds} {team}" + (f" p{pop}" if pop else "")
            task.live = (self, self.seats[(team, pop)])
            task.progress = lambda n: self.reporter.advance(n, desc)
        return task

    def _run_batch(self, executor: Any, batch: list[Phase]) -> None:
        """Train the phases of ``batch`` (at once on workers, else one after another) and
        commit each in order as soon as it and those before it are done. A phase that
        failed is not committed, nor any after it; the run then ends with its error."""
        in_process = getattr(executor, "in_process", False)
        tasks = [self._task(*phase, in_process) for phase in batch]
        fn = train_phase if in_process else run_phase_task
        done: dict[int, PhaseResult] = {}
        failed: dict[int, Any] = {}
        nxt = 0
        # closed on the way out: an interrupted driver stops the phases still training
        with contextlib.closing(executor.map(fn, tasks)) as results:
            for i, res in results:
                if isinstance(res, PhaseResult):
                    done[i] = res
                else:
                    failed[i] = res
                while nxt in done and not (failed and min(failed) <= nxt):
                    self._commit(tasks[nxt], done.pop(nxt))
                    nxt += 1
        self.dir.prune_checkpoints(set(self.ledger.checkpoints.values()))  # no phase is training
        if failed:
            first = min(failed)
            raise self._fault(tasks[first], failed[first])

    def _fault(self, task: PhaseTask, res: Any) -> BaseException:
        """A worker's failure as the error the same fault raises in this process."""
        who = f"team {task.team}" + (
            f" (population {task.population})" if self.population_size > 1 else ""
        )
        keep = (
            f"in round {task.round}, {who}: the run is kept up to its last committed "
            f"phase; continue with spwrap resume {self.run_dir}"
        )
        if isinstance(res, TaskFailed) and res.raised:
            return res.error(f"on a worker, {keep}")
        return RunStateError(f"{str(getattr(res, 'message', res)).rstrip('.')}; {keep}")

    def _commit(self, task: PhaseTask, res: PhaseResult) -> None:
        """Commit one phase (:meth:`Ledger.commit <spwrap.training.ledger.Ledger.commit>`),
        then log its metrics and report it."""
        metrics = self.ledger.commit(task, res)
        if online_gauntlet.due(task.round, self.raw.eval_every):
            metrics = self._gauntlet(task.seq, metrics)
        if task.live is None:
            self.reporter.advance(
                self.raw.steps_per_round,
                f"round {task.round + 1}/{self.raw.rounds} {task.team}"
                + (f" p{task.population}" if task.population else ""),
            )
        self.dir.log_phase(task.name, metrics)
        self.reporter.phase_done(metrics)

    def _gauntlet(self, seq: int, metrics: dict[str, Any]) -> dict[str, Any]:
        """The online gauntlet of committed phase ``seq``'s newest version, added to its
        metrics (in ``run.db`` too): :mod:`spwrap.training.online_gauntlet`."""
        rates = online_gauntlet.play(
            self.run_dir, self.store, metrics["version"], self.raw.eval_episodes
        )
        metrics = {**metrics, **rates}
        self.store.set_phase_metrics(seq, metrics)
        return metrics

    def _catch_up_gauntlets(self) -> None:
        """On resume: the gauntlet of every committed phase that is due and lacks it (a run
        killed between a commit and its gauntlet, or one given ``eval_every`` now)."""
        for seq in self.store.phase_seqs():
            m = self.store.phase_state(seq).get("metrics")
            if seq == 0 or not m or online_gauntlet.measured(m):
                continue
            if online_gauntlet.due(int(m["round"]), self.raw.eval_every):
                self._gauntlet(seq, m)

    # --- the end ------------------------------------------------------------------------
    def close(self) -> None:
        """Close every seat, the logs and the store; release the lock."""
        try:
            self._release_seats()
        finally:
            self.dir.close()

    def _abandon(self) -> None:
        """A new run that failed before its first phase leaves nothing behind."""
        try:
            self._release_seats()
        finally:
            self.dir.remove_new()

    def summary(self, seconds: float) -> dict[str, Any]:
        store = RunStore(self.run_dir / "run.db")
        try:
            versions = store.versions()
            episodes = store.episodes()
        finally:
            store.close()
        last = self.dir.last_metrics()
        return {
            "run_dir": str(self.run_dir),
            "seconds": round(seconds, 2),
            "rounds": self.raw.rounds,
            "versions": len(versions),
            "episodes": len(episodes),
            "teams": {
                t: {
                    "versions": sum(v.team == t for v in versions),
                    "last_win_rate": _finite(last.get(t, {}).get("win_rate")),
                    "last_mean_ep_length": _finite(last.get(t, {}).get("mean_ep_length")),
                }
                for t in self.team_order
            },
        }


def _finite(value: Any) -> float | None:
    """A metric as a number, or None where the round had none (no episode ended: NaN)."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None
