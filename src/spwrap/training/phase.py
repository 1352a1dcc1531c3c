"""One phase: one learner's training for ``steps_per_round`` steps, in the driver's process
or on a worker.

:func:`train_phase` is a top-level function given a :class:`PhaseTask` (the run directory,
the resolved config as plain data, the phase, and the checkpoint, pool state and win
statistics it starts from). It trains, writes the phase's version files and learner
checkpoint (files only, never ``run.db``) and returns a :class:`PhaseResult`: outcomes,
picks, the pool's new state, the versions' metadata and the checkpoint's hashes, for the
driver to commit. The learner is used only through the :class:`~spwrap.plugins.backend.Learner`
protocol; :class:`PhaseCallbacks` is what it reports to while it learns.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from spwrap.config.schema import resolve
from spwrap.config.tree import normalize
from spwrap.env.copies import as_env_error
from spwrap.errors import EnvError
from spwrap.executors.tasks import TaskFailed
from spwrap.plugins.backend import LearnCallbacks
from spwrap.policies.outcomes import WinStats
from spwrap.policies.pool import Pick, PickContext
from spwrap.storage.archive import Archive
from spwrap.storage.store import RunStore, VersionInfo
from spwrap.training.seats import RunParts, Seat
from spwrap.trust import no_imports_from


class PhaseCallbacks(LearnCallbacks):
    """Collects a phase's finished episodes, switches opponents per rollout, reports
    progress (every 256 timesteps and at the end of each learn)."""

    def __init__(self, seat: Seat, switch: str, advance: Callable[[int], None]) -> None:
        self.seat = seat
        self.switch = switch
        self.advance = advance
        self.outcomes: list[dict[str, Any]] = []
        self._last = 0

    def on_rollout_start(self) -> None:
        if self.switch == "rollout":
            self.seat.venv.resample_opponents()

    def on_step(
        self, num_timesteps: int, dones: np.ndarray, infos: Sequence[dict[str, Any]]
    ) -> None:
        k = self.seat.venv.k
        for i, done in enumerate(dones):
            if done and i % k == 0:
                out = dict(infos[i]["outcome"])
                out["timesteps"] = num_timesteps
                self.outcomes.append(out)
        if num_timesteps - self._last >= 256:
            self.advance(num_timesteps - self._last)
            self._last = num_timesteps

    def on_learn_end(self, num_timesteps: int) -> None:
        self.advance(num_timesteps - self._last)
        self._last = num_timesteps


@dataclass
class PhaseTask:
    """What one learner's phase starts from (plain data a worker can be sent).

    ``live`` (only in the driver's own process) is the :class:`RunParts` and the
    :class:`Seat` of a learner already in memory, in the state its checkpoint holds;
    ``progress`` (only there too) receives the timesteps done.
    """

    run_dir: str  # absolute
    shown_dir: str  # as the user gave it, for messages
    config: dict[str, Any]
    seq: int
    round: int
    team: str
    population: int
    checkpoint: str
    hashes: dict[str, str]
    pool_state: dict[str, Any]
    win_stats: WinStats
    live: tuple[RunParts, Seat] | None = None
    progress: Callable[[int], None] | None = None

    @property
    def name(self) -> str:
        return f"{self.team}-p{self.population}"

    def __getstate__(self) -> dict[str, Any]:  # what a worker is sent: never a live learner
        return {**self.__dict__, "live": None, "progress": None}


@dataclass
class PhaseResult:
    """What one phase produced: the files it wrote and the facts for the driver to commit.

    ``versions`` holds each new version's metadata (its row, less the Elo the driver adds)
    with the slice of ``outcomes`` of the chunk it ends.
    """

    seq: int
    start_version: str
    outcomes: list[dict[str, Any]]
    versions: list[tuple[VersionInfo, int, int]]
    picks: list[Pick]
    pool_state: dict[str, Any]
    checkpoint: str
    hashes: dict[str, str]
    timesteps: int
    n_envs: int
    seconds: float
    match_rows: list[tuple[str, str, Any, list[Any]]] = field(default_factory=list)
    match_env: str = ""


class PhaseEvaluator:
    """The competitive sampler's online master tournament during one phase: the learner's
    newest version against each of ``version_ids`` (the other teams by their newest),
    played as matches of the evaluation engine in this process, read from the cache but
    never written to it: the new rows go back to the driver (:attr:`rows`), which stores
    them with the phase."""

    def __init__(
        self,
        run_dir: Path,
        archive: Archive,
        team: str,
        pop: int,
        team_order: Sequence[str],
        seed: int,
    ) -> None:
        self.run_dir = run_dir
        self.archive = archive
        self.team = team
        self.pop = pop
        self.team_order = list(team_order)
        self.seed = seed
        self.rows: list[tuple[str, str, Any, list[Any]]] = []
        self.env = ""

    def __call__(self, opp_team: str, version_ids: list[str], episodes: int) -> dict[str, float]:
        from spwrap.evaluation.engine import EvalRun, MatchRunner, MatchSpec

        team, archive = self.team, self.archive

        def latest(t: str, pop: int | None = None) -> VersionInfo:
            v = archive.latest(t, pop)
            assert v is not None, f"team {t} has no version"  # version 0 is made first
            return v

        with EvalRun(self.run_dir) as run:
            others = {
                t: run.player(latest(t)) for t in self.team_order if t not in (team, opp_team)
            }
            me = run.player(latest(team, self.pop))
            specs = [
                MatchSpec(
                    (me, run.player(archive.get(vid)), *others.values()),
                    episodes=episodes,
                    seed=self.seed,
                )
                for vid in version_ids
            ]
            runner = MatchRunner(  # on the pack's batched core when the run trains on it
                run.env, n_envs=min(64, episodes * len(specs)), batched=run.cfg.raw.batched
            )
            runner.workers = None  # the matches of a phase are played where the phase runs
            results = runner.play(specs, [run], save=False)
            self.rows.extend(runner.unsaved)
            self.env = runner.fingerprint  # the rows' keys were made with it
        return {vid: res.win_rate(team) for vid, res in zip(version_ids, results)}


def _open_parts(task: PhaseTask) -> RunParts:
    """A worker's view of the run: the driver's resolved config, resolved again here."""
    no_imports_from(task.run_dir)  # a module shipped inside the run is never imported
    from spwrap.plugins.registry import get_registry

    return RunParts(resolve(normalize(task.config), get_registry()))


def train_phase(task: PhaseTask) -> PhaseResult:
    """Train one learner for one phase and write its files; return what to commit.

    In the driver's process the task may carry the learner in memory (``task.live``); on a
    worker the learner is made from the run's config and loaded from ``task.checkpoint``,
    which gives the same training (the checkpoint holds the learner's whole state). Every
    phase begins the learner (its random sources, fresh episodes) and seeds the env copies
    from ``seed`` and ``seq``. Nothing is written to ``run.db``: a worker opens it read-only.
    """
    t0 = time.time()
    if task.live is not None:
        parts, seat = task.live
        return _train(parts, seat, seat.pool.archive, task, t0)
    parts = _open_parts(task)
    parts.set_threads()  # a worker's own process: kept for its life
    store = RunStore.reader(parts.run_dir / "run.db")
    try:
        archive = Archive(parts.run_dir, store, cache_size=parts.raw.opponent_cache)
        seat = parts.make_seat(archive, task.team, task.population, task.checkpoint, task.hashes)
        try:
            return _train(parts, seat, archive, task, t0)
        finally:
            seat.close()
    finally:
        store.close()


def run_phase_task(task: PhaseTask) -> PhaseResult | TaskFailed:
    """A worker's entry point: :func:`train_phase`, any exception returned as a
    :class:`~spwrap.executors.tasks.TaskFailed` for the driver to raise again."""
    try:
        return train_phase(task)
    except Exception as exc:
        return TaskFailed.of(exc)


def _train(
    parts: RunParts, seat: Seat, archive: Archive, task: PhaseTask, t0: float
) -> PhaseResult:
    seq, rnd, team, pop = task.seq, task.round, task.team, task.population
    pool = seat.pool
    pool.load_state_dict(task.pool_state)
    pool.win_stats = {t: dict(v) for t, v in task.win_stats.items()}
    evaluator = PhaseEvaluator(parts.run_dir, archive, team, pop, parts.team_order, parts.raw.seed)
    pool.evaluator = evaluator
    pool.picks = []
    if any(pool.bots.values()):  # made anew: a bot's own noise restarts with each phase
        bot_seed = ((parts.raw.seed + pop) * 100_003 + seq) % 2**32
        pool.bots = {t: parts._bots(t, bot_seed) for t in pool.bots}
    start_version = archive.latest(team, pop)
    assert start_version is not None
    pool.context = PickContext(rnd, team, pop, start_version.id)
    # Every phase starts from fresh episodes and seeds of its own: a resumed run trains
    # exactly as an uninterrupted one (same picks, same episodes, same weights for PPO).
    phase_seed = (parts.raw.seed * 100_003 + seq) % 2**32
    seat.learner.begin_phase(phase_seed)
    seat.venv.seed(phase_seed)

    def env_fault(exc: Exception) -> EnvError | None:
        """An env fault of this phase as one line: the fault, the phase, what to do."""
        fault = as_env_error(exc)
        if fault is None:
            return None
        who = f"team {team}" + (f" (population {pop})" if parts.population_size > 1 else "")
        return EnvError(
            f"{fault}; in round {rnd}, {who}: the run is kept up to its last "
            f"committed phase; fix the env and continue with spwrap resume "
            f"{task.shown_dir}"
        )

    try:  # an env fault ends the run; nothing of this phase is committed
        pool.prepare(rnd)
    except Exception as exc:
        if (err := env_fault(exc)) is None:
            raise
        raise err from exc
    cb = PhaseCallbacks(seat, parts.raw.switch, task.progress or (lambda n: None))
    versions: list[tuple[VersionInfo, int, int]] = []
    first_idx = len(archive.versions(team, pop))
    for j, chunk in enumerate(parts._chunks()):
        before = len(cb.outcomes)
        try:
            seat.learner.learn(chunk, cb)
        except Exception as exc:
            if (err := env_fault(exc)) is None:
                raise
            raise err from exc
        tensors, arch = seat.learner.export()
        steps = seat.learner.num_timesteps
        info = archive.write(team, pop, rnd, steps, tensors, arch, idx=first_idx + j)
        versions.append((info, before, len(cb.outcomes)))
    checkpoint, hashes = parts.checkpoint(seat, seq)
    return PhaseResult(
        seq,
        start_version.id,
        cb.outcomes,
        versions,
        pool.take_picks(),
        pool.state_dict(),
        checkpoint,
        hashes,
        seat.learner.num_timesteps,
        seat.venv.num_envs,
        round(time.time() - t0, 3),
        evaluator.rows,
        evaluator.env,
    )
