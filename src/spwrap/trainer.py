"""The alternating self-play loop.

For each round, for each team in ``team_order``, for each population: train
``steps_per_round`` learner timesteps against opponents drawn from the archive, save
``save_every`` versions, and commit the phase (episodes, picks, sampler state, learner
checkpoint) in one transaction. A killed run resumes after its last committed phase.

**Where a phase runs.** One phase is one learner's training: :func:`train_phase`, a
top-level function given a :class:`PhaseTask` (the run directory, the resolved config as
plain data, the phase, and the checkpoint, pool state and win statistics it starts from).
It trains, writes the phase's version files and learner checkpoint (files only) and returns
a :class:`PhaseResult`: outcomes, picks, the pool's new state, the versions' metadata and
the checkpoint's hashes. The driver (:class:`Trainer`, the run's one writer) commits each
result: version rows, episodes, picks, the online Elo replayed outcome by outcome, the phase
state. The P phases of one team in one round start from committed state only (a learner's
opponents are other teams' versions), so with ``executor=local|ray`` they train at once on
workers, each loading its learner from its checkpoint (hash-checked, no pickle), and the
driver commits them in population order: the run is bit for bit the one ``executor=null``
trains in this process, one phase after another, through the same function.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import io
import itertools
import json
import os
import shutil
import sqlite3
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import set_random_seed

from spwrap.backends import check_spaces
from spwrap.batched import BatchedSelfPlayVecEnv
from spwrap.builtin.sb3 import SB3Learner
from spwrap.config import ResolvedConfig, dump_yaml, flatten, normalize, resolve, run_identity
from spwrap.envcopy import as_env_error, describe_exception, make_pack_env
from spwrap.errors import ConfigError, EnvError, RunStateError, SpwrapError, TeamSpecError, nearest
from spwrap.evaluation.matches import TaskFault
from spwrap.evaluation.ratings import OnlineElo
from spwrap.pool import ENSEMBLE_SEP, ArchivePool, Pick
from spwrap.selfplay import SelfPlayVecEnv
from spwrap.storage.archive import Archive, atomic_write, utc_now
from spwrap.storage.lock import RunLock
from spwrap.storage.store import EpisodeRow, RunStore, VersionInfo
from spwrap.teams import TeamSpec
from spwrap.trust import inside, no_imports_from

METRIC_FIELDS = [
    "round",
    "team",
    "population",
    "version",
    "timesteps",
    "episodes",
    "win_rate",
    "draw_rate",
    "mean_reward",
    "mean_ep_length",
    "elo",
    "seconds",
]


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


@dataclass
class Slot:
    """One learner: a (team, population) with its env, opponents and model."""

    team: str
    population: int
    algo: str
    venv: SelfPlayVecEnv | BatchedSelfPlayVecEnv
    pool: ArchivePool
    learner: SB3Learner


class PhaseCallback(BaseCallback):
    """Collects finished episodes, switches opponents per rollout, reports progress."""

    def __init__(self, slot: Slot, switch: str, advance: Callable[[int], None]) -> None:
        super().__init__()
        self.slot = slot
        self.switch = switch
        self.advance = advance
        self.outcomes: list[dict[str, Any]] = []
        self._last = 0

    def _on_rollout_start(self) -> None:
        if self.switch == "rollout":
            self.slot.venv.resample_opponents()

    def _on_step(self) -> bool:
        k = self.slot.venv.k
        for i, done in enumerate(self.locals["dones"]):
            if done and i % k == 0:
                out = dict(self.locals["infos"][i]["outcome"])
                out["timesteps"] = int(self.num_timesteps)
                self.outcomes.append(out)
        if self.num_timesteps - self._last >= 256:
            self.advance(self.num_timesteps - self._last)
            self._last = self.num_timesteps
        return True

    def _on_training_end(self) -> None:
        self.advance(self.num_timesteps - self._last)
        self._last = self.num_timesteps


def summarize(outcomes: list[dict[str, Any]], team: str) -> dict[str, float]:
    n = len(outcomes)
    if n == 0:
        return {
            "episodes": 0,
            "win_rate": float("nan"),
            "draw_rate": float("nan"),
            "mean_reward": float("nan"),
            "mean_ep_length": float("nan"),
        }
    return {
        "episodes": n,
        "win_rate": float(np.mean([o["winner"] == team for o in outcomes])),
        "draw_rate": float(np.mean([o["winner"] is None for o in outcomes])),
        "mean_reward": float(np.mean([o["returns"][team] for o in outcomes])),
        "mean_ep_length": float(np.mean([o["length"] for o in outcomes])),
    }


WinStats = dict[str, dict[str, tuple[int, int]]]


def count_outcome(stats: WinStats, opponents: dict[str, str], won: bool) -> None:
    """Add one episode to a learner's wins and games against each opponent version."""
    for team, label in opponents.items():
        for vid in label.split(ENSEMBLE_SEP):
            wins, games = stats.setdefault(team, {}).get(vid, (0, 0))
            stats[team][vid] = (wins + int(won), games + 1)


class RunParts:
    """What a run is made of, from its resolved config: the pack, its teams and their order,
    the population, the sampler's parameters, and how to make one learner (env copies,
    opponent pool, model). The driver and every worker make learners through it.

    Args:
        cfg: the resolved config (``cfg.run_dir`` is the run directory).
    """

    def __init__(self, cfg: ResolvedConfig) -> None:
        self.cfg = cfg
        self.raw = cfg.raw
        self.run_dir = Path(cfg.run_dir)
        self.pack = cfg.env.item
        self.env_params = cfg.env.params
        self.teams = self._resolve_teams()
        self.team_order = self._team_order()
        self.population_size = self._population_size()
        self.sampler_params = self._sampler_params()

    def make_env(self, render_mode: str | None = None) -> Any:
        """A new env of the run's pack; a constructor that raises is an EnvError naming it."""
        return make_pack_env(self.pack, self.env_params, render_mode)

    def _resolve_teams(self) -> dict[str, list[str]]:
        cfg_teams = {t: tc.agents for t, tc in self.raw.teams.items() if tc.agents}
        spec = TeamSpec(cfg_teams) if cfg_teams else self.pack.team_spec(self.env_params)
        env = self.make_env()
        try:
            teams = spec.resolve(env.possible_agents)
        finally:
            env.close()
        for t in self.raw.teams:
            if t not in teams:
                raise TeamSpecError(
                    f"teams.{t}: no such team; teams: " + ", ".join(nearest(t, teams))
                )
        return teams

    def _team_order(self) -> list[str]:
        order = self.raw.team_order or list(self.teams)
        bad = [t for t in order if t not in self.teams]
        if bad or sorted(set(order)) != sorted(self.teams) or len(order) != len(self.teams):
            raise ConfigError(
                f"team_order={order} must list each team once: " + ", ".join(self.teams)
            )
        return order

    def _population_size(self) -> int:
        """``population_size`` of the run, else the population sampler's default, else 1."""
        if self.raw.population_size is not None:
            return self.raw.population_size
        return int(getattr(self.cfg.sampler.params, "population_size", 1))

    def _sampler_params(self) -> Any:
        params = self.cfg.sampler.params
        if "population_size" in type(params).model_fields:
            params = params.model_copy(update={"population_size": self.population_size})
        return params

    def _bots(self, team: str, seed: int) -> dict[str, Any]:
        """The scripted bots ``sampler.scripted`` names, made for ``team``."""
        names = list(self.sampler_params.scripted)
        if not names:
            return {}
        factories = self.pack.scripted_opponents(self.env_params)
        probe = self.make_env()
        try:
            agent = self.teams[team][0]
            bots = {}
            for name in names:
                if name not in factories:
                    raise ConfigError(
                        f"sampler.scripted: env pack {self.pack.name!r} has no bot "
                        f"{name!r}; it has: " + (", ".join(nearest(name, factories)) or "none")
                    )
                bots[name] = factories[name](
                    team, probe.observation_space(agent), probe.action_space(agent), seed
                )
        finally:
            probe.close()
        return bots

    def make_venv(self, team: str, pool: ArchivePool) -> SelfPlayVecEnv | BatchedSelfPlayVecEnv:
        """The learner's VecEnv: over the pack's batched core if it has one, else over
        ``n_envs`` env objects."""
        core = None
        if self.raw.batched:
            try:
                core = self.pack.make_batched_env(self.env_params, self.raw.n_envs)
            except SpwrapError:
                raise
            except Exception as exc:
                raise EnvError(
                    f"env pack {self.pack.name!r} could not make its batched core of "
                    f"{self.raw.n_envs} copies: it raised "
                    f"{describe_exception(exc)}"
                ) from exc
        if core is not None:
            return BatchedSelfPlayVecEnv(
                core,
                self.teams,
                team,
                pool,
                switch=self.raw.switch,
                deterministic_opponents=self.raw.deterministic_opponents,
                check_finite=self.raw.check_finite,
            )
        return SelfPlayVecEnv(
            [self.make_env] * self.raw.n_envs,
            self.teams,
            team,
            pool,
            outcome=self.pack.outcome,
            switch=self.raw.switch,
            deterministic_opponents=self.raw.deterministic_opponents,
            check_finite=self.raw.check_finite,
        )

    def _algo(self, team: str) -> Any:
        return self.cfg.team_algos.get(team, self.cfg.algo)

    def _chunks(self) -> Iterator[int]:
        """The learner steps between two saved versions of a phase (``save_every`` chunks)."""
        n, k = self.raw.steps_per_round, self.raw.save_every
        return (n // k + (1 if i < n % k else 0) for i in range(k))

    def _steps_hint(self) -> int:
        """The smallest chunk: a PPO rollout left unset shrinks to fit it."""
        return self.raw.steps_per_round // self.raw.save_every

    def make_slot(
        self,
        archive: Archive,
        team: str,
        pop: int,
        checkpoint: str | None = None,
        hashes: dict[str, str] | None = None,
    ) -> Slot:
        """The learner ``(team, pop)``: its opponent pool (samplers and generators seeded from
        ``seed``, the team and the population), env copies and model, new or loaded from
        ``checkpoint`` (relative to the run) after checking every file against ``hashes``."""
        seed = self.raw.seed
        ti = self.team_order.index(team)
        algo = self._algo(team)
        lseed = (seed + pop) % 2**32  # learner i is seeded seed + i
        opp_teams = [t for t in self.team_order if t != team]
        spec = self.cfg.sampler.item
        samplers = {t: spec.make(self.sampler_params) for t in opp_teams}
        rngs = {
            t: np.random.default_rng([seed, ti, pop, self.team_order.index(t)]) for t in opp_teams
        }
        pool = ArchivePool(
            archive,
            samplers,
            rngs,
            learner_team=team,
            population=pop,
            bots={t: self._bots(t, lseed) for t in opp_teams},
        )
        venv = self.make_venv(team, pool)
        try:
            check_spaces(algo.name, venv.action_space, team)
            if checkpoint is None:
                learner = algo.item.make_learner(
                    venv, algo.params, lseed, team=team, steps_hint=self._steps_hint()
                )
            else:
                learner = algo.item.load_learner(
                    self.run_dir / checkpoint,
                    venv,
                    algo.params,
                    lseed,
                    team=team,
                    steps_hint=self._steps_hint(),
                    hashes=hashes,
                )
        except Exception:
            venv.close()
            raise
        learner.set_tensorboard(self.run_dir / "tb" / f"{team}-p{pop}")
        return Slot(team, pop, algo.name, venv, pool, learner)

    def checkpoint(self, slot: Slot, seq: int) -> tuple[str, dict[str, str]]:
        """Save the slot's learner as ``learners/<team>-p<pop>-s<seq>.safetensors`` (+
        ``.json``, + ``.buffer.safetensors`` for SAC); return that path, relative to the
        run, and the sha256 of each file (for the phase state)."""
        name = f"{slot.team}-p{slot.population}"
        rel = Path("learners") / f"{name}-s{seq:05d}.safetensors"
        hashes = slot.learner.save(self.run_dir / rel, root=self.run_dir)  # atomic, no pickle
        return rel.as_posix(), hashes


# --- one phase: runs in the driver (executor=null) or on a worker -------------------------
@dataclass
class PhaseTask:
    """What one learner's phase starts from (plain data a worker can be sent).

    ``live`` (only in the driver's own process) is the :class:`RunParts` and the
    :class:`Slot` of a learner already in memory, in the state its checkpoint holds;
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
    live: tuple[RunParts, Slot] | None = None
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
        from spwrap.evaluation.matches import EvalRun, MatchRunner, MatchSpec

        team, archive = self.team, self.archive
        with EvalRun.open(self.run_dir) as run:
            others = {
                t: run.player(archive.latest(t))
                for t in self.team_order
                if t not in (team, opp_team)
            }
            me = run.player(archive.latest(team, self.pop))
            specs = [
                MatchSpec(
                    (me, run.player(archive.get(vid)), *others.values()),
                    episodes=episodes,
                    seed=self.seed,
                )
                for vid in version_ids
            ]
            runner = MatchRunner(run.env, n_envs=min(64, episodes * len(specs)))
            runner.workers = None  # the matches of a phase are played where the phase runs
            results = runner.play(specs, [run], save=False)
            self.rows.extend(runner.unsaved)
            self.env = run.env.fingerprint
        return {vid: res.win_rate(team) for vid, res in zip(version_ids, results)}


def _open_parts(task: PhaseTask) -> RunParts:
    """A worker's view of the run: the driver's resolved config, resolved again here."""
    no_imports_from(task.run_dir)  # a module shipped inside the run is never imported
    from spwrap.registry import get_registry

    return RunParts(resolve(normalize(task.config), get_registry()))


def train_phase(task: PhaseTask) -> PhaseResult:
    """Train one learner for one phase and write its files; return what to commit.

    In the driver's process the task may carry the learner in memory (``task.live``); on a
    worker the learner is made from the run's config and loaded from ``task.checkpoint``,
    which gives the same training (the checkpoint holds the learner's whole state). Every
    phase seeds SB3, the action space and the env copies from ``seed`` and ``seq`` and
    starts fresh episodes. Nothing is written to ``run.db``: a worker opens it read-only.
    """
    t0 = time.time()
    if task.live is not None:
        parts, slot = task.live
        return _train(parts, slot, slot.pool.archive, task, t0)
    parts = _open_parts(task)
    store = RunStore.reader(parts.run_dir / "run.db")
    try:
        archive = Archive(parts.run_dir, store, cache_size=parts.raw.opponent_cache)
        slot = parts.make_slot(archive, task.team, task.population, task.checkpoint, task.hashes)
        try:
            return _train(parts, slot, archive, task, t0)
        finally:
            slot.venv.close()
            slot.learner.model.logger.close()
    finally:
        store.close()


def run_phase_task(task: PhaseTask) -> PhaseResult | TaskFault:
    """A worker's entry point: :func:`train_phase`, any exception returned as a
    :class:`~spwrap.evaluation.matches.TaskFault` for the driver to raise again."""
    try:
        return train_phase(task)
    except Exception as exc:
        return TaskFault.of(exc)


def _train(
    parts: RunParts, slot: Slot, archive: Archive, task: PhaseTask, t0: float
) -> PhaseResult:
    seq, rnd, team, pop = task.seq, task.round, task.team, task.population
    pool = slot.pool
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
    pool.context = (rnd, team, pop, start_version.id)
    # Every phase starts from fresh episodes and seeds of its own: a resumed run trains
    # exactly as an uninterrupted one (same picks, same episodes, same weights for PPO).
    phase_seed = (parts.raw.seed * 100_003 + seq) % 2**32
    set_random_seed(phase_seed)
    slot.learner.model.action_space.seed(phase_seed)
    slot.venv.seed(phase_seed)
    slot.learner.model._last_obs = None  # SB3 resets the env at the next learn()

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
    cb = PhaseCallback(slot, parts.raw.switch, task.progress or (lambda n: None))
    versions: list[tuple[VersionInfo, int, int]] = []
    first_idx = len(archive.versions(team, pop))
    for j, chunk in enumerate(parts._chunks()):
        before = len(cb.outcomes)
        try:
            slot.learner.learn(chunk, callback=cb)
        except Exception as exc:
            if (err := env_fault(exc)) is None:
                raise
            raise err from exc
        tensors, arch = slot.learner.export()
        info = archive.write(
            team, pop, first_idx + j, rnd, slot.learner.num_timesteps, tensors, arch
        )
        versions.append((info, before, len(cb.outcomes)))
    checkpoint, hashes = parts.checkpoint(slot, seq)
    return PhaseResult(
        seq,
        start_version.id,
        cb.outcomes,
        versions,
        pool.take_picks(),
        pool.state_dict(),
        checkpoint,
        hashes,
        slot.learner.num_timesteps,
        slot.venv.num_envs,
        round(time.time() - t0, 3),
        evaluator.rows,
        evaluator.env,
    )


class InProcess:
    """``executor=null``: each task in this process, when the driver asks for the next
    result (so it commits a phase before the next one starts), exceptions as raised."""

    name = "in-process"
    max_parallel = 1
    in_process = True

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[tuple[int, Any]]:
        for i, item in enumerate(items):
            yield i, fn(item)

    def close(self) -> None:
        pass


class Trainer(RunParts):
    """Builds every learner of a run and trains them in turn.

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
        self._created_dir = False
        self._existing: set[str] = set()
        super().__init__(cfg)
        self.lock = RunLock(self.run_dir)
        self._prepare_dir()  # takes the lock and opens the store
        self.archive = Archive(self.run_dir, self.store, cache_size=self.raw.opponent_cache)
        self.slots: dict[tuple[str, int], Slot] = {}
        self._learner_ckpts: dict[str, str] = {}
        self._learner_hashes: dict[str, dict[str, str]] = {}  # name -> {file: sha256}
        #: name -> the pool state and win statistics of its last committed phase
        self._pool_states: dict[str, dict[str, Any]] = {}
        self._win: dict[str, WinStats] = {}
        self._tb: dict[str, Any] = {}
        self.elo = OnlineElo(k=self.raw.elo_k)
        self._metrics_path = self.run_dir / "metrics.csv"

    # --- setup --------------------------------------------------------------------------
    def _prepare_dir(self) -> None:
        """Take the run's write lock, then open (resume) or create (run) its store.

        A new run's ``run.db`` appears (by a rename) only once it holds the schema and the
        resolved config and ``config.yaml`` is written: a folder with a ``run.db`` is a run,
        resumable from any moment.
        """
        d = self.run_dir
        if self.resuming:
            if not (d / "run.db").is_file():
                raise RunStateError(
                    f"{d} is not a spwrap run (no run.db); start one with spwrap run"
                )
            self.lock.acquire()
            try:
                RunStore.reader(d / "run.db").close()  # a spwrap database, as a reader sees it
                self.store = RunStore(d / "run.db")
                self._check_config()
            except BaseException:
                self.lock.release()
                raise
            return
        if (d / "run.db").exists():
            raise RunStateError(
                f"run directory {d} already holds a run; continue it with "
                f"'spwrap resume {d}' or choose another run_dir="
            )
        self._created_dir = not d.exists()
        self._existing = set(os.listdir(d)) if d.is_dir() else set()
        try:
            d.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RunStateError(f"cannot create run directory {d}: {exc.strerror}") from None
        self.lock.acquire()
        if (d / "run.db").exists():  # another process made it between our check and the lock
            self.lock.release()
            raise RunStateError(
                f"run directory {d} already holds a run; continue it with "
                f"'spwrap resume {d}' or choose another run_dir="
            )
        try:
            # run.db is made under another name and renamed last: a folder that has a
            # run.db also has its schema, its config in meta and its config.yaml.
            new = d / ".run.db.new"
            for leftover in (new, d / ".run.db.new-wal", d / ".run.db.new-shm"):
                leftover.unlink(missing_ok=True)
            store = RunStore(new)
            store.set_meta("config", run_identity(self.cfg))
            store.close()
            atomic_write(d / "config.yaml", dump_yaml(self.cfg.as_dict()).encode())
            os.replace(new, d / "run.db")
            self.store = RunStore(d / "run.db")
        except BaseException:
            self._abandon()
            raise

    def _check_config(self) -> None:
        """Refuse to resume with a ``config.yaml`` edited since the run started."""
        stored = self.store.meta("config")
        now = run_identity(self.cfg)
        if stored is None:  # a run made before spwrap kept its config in run.db
            self.store.set_meta("config", now)
            return
        old, new = flatten(stored), flatten(now)
        # A key the stored config lacks was added to spwrap since, with its default: not an
        # edit. (A key that no longer exists fails validation before this.)
        keys = sorted(k for k in old if old[k] != new.get(k, old[k]) or k not in new)
        if keys:
            shown = "; ".join(
                f"{k}: {old.get(k, '(unset)')} -> {new.get(k, '(unset)')}" for k in keys[:4]
            ) + ("; ..." if len(keys) > 4 else "")
            raise RunStateError(
                f"{self.run_dir}/config.yaml differs from the config the run was started with "
                f"({shown}); resume refuses, since only rounds= may change (spwrap resume RUN "
                f"rounds=N): restore config.yaml, or start a new run with the new settings"
            )

    def _abandon(self) -> None:
        """A new run that failed before its first phase leaves nothing behind."""
        self.close()
        if self._created_dir:
            shutil.rmtree(self.run_dir, ignore_errors=True)
            return
        for name in set(os.listdir(self.run_dir)) - self._existing:  # only what we made
            path = self.run_dir / name
            if path.is_dir():
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)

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
                slot = self.make_slot(
                    self.archive,
                    team,
                    pop,
                    None if checkpoints is None else checkpoints[name],
                    None if checkpoints is None else (hashes or {}).get(name),
                )
                slot.pool.win_stats = self._win_stats(team, pop)
                self.slots[(team, pop)] = slot

    def _check_memory(self) -> None:
        """Refuse a run whose buffers cannot fit in memory, before anything is allocated."""
        from spwrap.budget import check_memory

        probe = self.make_env()
        try:
            obs = {t: probe.observation_space(a[0]).shape for t, a in self.teams.items()}
            act = {t: probe.action_space(a[0]).shape for t, a in self.teams.items()}
        finally:
            probe.close()
        check_memory(self.cfg, obs, act, {t: len(a) for t, a in self.teams.items()})

    # --- checkpoints --------------------------------------------------------------------
    def _checkpoint(self, slot: Slot, seq: int) -> str:
        """:meth:`RunParts.checkpoint`, its hashes kept for the next phase state."""
        rel, hashes = self.checkpoint(slot, seq)
        self._learner_hashes[f"{slot.team}-p{slot.population}"] = hashes
        return rel

    def _prune_checkpoints(self, keep: set[str]) -> None:
        """Delete every learner file whose stem (``<team>-p<pop>-s<seq>``, shared by the
        ``.safetensors``, ``.json`` and ``.buffer.safetensors`` of one checkpoint) no
        committed phase points to; leftovers of older formats and temp files go too.
        Called only while no phase is training (a worker may be writing its files)."""
        stems = {Path(k).name.split(".")[0] for k in keep}
        folder = self.run_dir / "learners"
        if not folder.is_dir():  # killed before the first checkpoint was written
            return
        for p in folder.iterdir():
            if p.name.split(".")[0] not in stems:
                p.unlink(missing_ok=True)

    def _win_stats(self, team: str, pop: int) -> WinStats:
        """Learner wins and games against each opponent version, from committed episodes."""
        stats: WinStats = {}
        for row in self.store.conn.execute(
            "SELECT opponents, winner FROM episodes WHERE team = ? AND population = ?", (team, pop)
        ):
            count_outcome(stats, json.loads(row["opponents"]), row["winner"] == team)
        return stats

    def _phase_state(self, learners: dict[str, str], versions: list[str]) -> dict[str, Any]:
        files = self._learner_hashes
        return {
            "learners": learners,
            "learner_files": {n: files[n] for n in learners if n in files},
            "versions": versions,
            "elo": self.elo.state_dict(),
            "pools": dict(self._pool_states),
        }

    # --- the loop -----------------------------------------------------------------------
    def n_phases(self) -> int:
        return self.raw.rounds * len(self.team_order) * self.population_size

    def phases(self, start: int = 0) -> Iterator[tuple[int, str, int]]:
        """(round, team, population) of every phase from index ``start``, made lazily."""
        per_round = len(self.team_order) * self.population_size
        for i in range(start, self.n_phases()):
            rnd, rest = divmod(i, per_round)
            team, pop = divmod(rest, self.population_size)
            yield rnd, self.team_order[team], pop

    def batches(self, start: int = 0) -> Iterator[list[tuple[int, int, str, int]]]:
        """``(seq, round, team, population)`` of every phase after ``start``, grouped: the
        populations of one team in one round (or the rest of them, on resume), which train
        at once with an executor. Made lazily."""
        numbered = ((seq, *ph) for seq, ph in enumerate(self.phases(start), start=start + 1))
        for _, group in itertools.groupby(numbered, key=lambda p: (p[1], p[2])):
            yield list(group)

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

    def _open_executor(self) -> Any:
        """Where phases run: :class:`InProcess` (``executor=null``), else the executor of
        :mod:`spwrap.executors`, at most one task per learner of a team."""
        if self.raw.executor is None:
            return InProcess()
        from spwrap.executors import cpu_count, make_executor

        name, most = self.raw.executor, self.raw.max_parallel
        if name == "local":  # the cores shared by the learners that train at once
            most = min(most or cpu_count(), self.population_size)
            if most == 1:  # nothing trains at once: here, as executor=null (the same run)
                return InProcess()
        ex = make_executor(
            name,
            most,
            self.raw.ray.address,
            self.raw.ray.num_cpus_per_task,
            threads=self.raw.threads,
        )
        ex.max_parallel = min(ex.max_parallel, self.population_size)
        return ex

    def _start(self, in_process: bool = True) -> int:
        """Build every learner, from the last committed phase when resuming; return the
        number of phases done. Each learner's checkpoint is loaded (and so checked) here;
        when phases run on workers the learners are then let go."""
        state = self._resume_point() if self.resuming else None
        if state is None:  # a new run, or one killed before its first committed phase
            self.build()
            done = self._initial_versions()
        else:
            self.build(state["learners"], state.get("learner_files"))
            # build checked every file against these before loading it
            self._learner_hashes = {
                f"{t}-p{p}": dict(state["learner_files"][f"{t}-p{p}"]) for t, p in self.slots
            }
            for (team, pop), slot in self.slots.items():
                slot.pool.load_state_dict(state["pools"][f"{team}-p{pop}"])
            self._learner_ckpts = dict(state["learners"])
            self.elo.load_state_dict(state.get("elo", {}))
            self.archive.discard_orphans()  # files of a phase never committed
            self.store.set_meta("status", "running")
            self._rebuild_metrics()
            done = int(state["seq"])
        for (team, pop), slot in self.slots.items():
            self._pool_states[f"{team}-p{pop}"] = slot.pool.state_dict()
            self._win[f"{team}-p{pop}"] = slot.pool.win_stats
        if not in_process:
            self._release_slots()
        return done

    def _release_slots(self) -> None:
        for slot in self.slots.values():
            slot.venv.close()
            slot.learner.model.logger.close()
        self.slots = {}

    def _run(self) -> dict[str, Any]:
        import torch

        threads = torch.get_num_threads()
        torch.set_num_threads(self.raw.threads)  # the weights depend on it: the run's own
        try:
            return self._run_phases()
        finally:
            torch.set_num_threads(threads)

    def _run_phases(self) -> dict[str, Any]:
        t0 = time.time()
        executor = None
        try:
            executor = self._open_executor()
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
            atomic_write(self.run_dir / "config.yaml", dump_yaml(self.cfg.as_dict()).encode())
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
        return self.summary(time.time() - t0)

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
            self._learner_ckpts[name],
            dict(self._learner_hashes[name]),
            self._pool_states[name],
            self._win[name],
        )
        if in_process:
            desc = f"round {rnd + 1}/{self.raw.rounds} {team}" + (f" p{pop}" if pop else "")
            task.live = (self, self.slots[(team, pop)])
            task.progress = lambda n: self.reporter.advance(n, desc)
        return task

    def _run_batch(self, executor: Any, batch: list[tuple[int, int, str, int]]) -> None:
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
        self._prune_checkpoints(set(self._learner_ckpts.values()))  # no phase is training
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
        if isinstance(res, TaskFault):
            return res.error(f"on a worker, {keep}")
        return RunStateError(f"{str(getattr(res, 'message', res)).rstrip('.')}; {keep}")

    def _commit(self, task: PhaseTask, res: PhaseResult) -> None:
        """Commit one phase as the sequential loop always did: version rows (with the Elo
        replayed up to each version), then episodes, picks, match rows and the phase state
        in one transaction; the learner's win statistics after."""
        team, pop, rnd, seq = task.team, task.population, task.round, task.seq
        name = task.name
        outcomes = res.outcomes
        new_versions = []
        for info, a, b in res.versions:
            for o in outcomes[a:b]:
                self.elo.record_outcome(name, team, o["opponents"], o["winner"], sep=ENSEMBLE_SEP)
            m = summarize(outcomes[a:b], team) | {"elo": self.elo.rating(name)}
            v = replace(info, metrics=m)
            self.archive.register(v)
            self.elo.add_version(name, v.id)
            new_versions.append(v.id)
        metrics = summarize(outcomes, team)
        if not outcomes:
            per_copy = self.raw.steps_per_round // res.n_envs
            warnings.warn(
                f"round {rnd} {team}: no episode finished. Each phase starts fresh episodes "
                f"(as SB3's learn() does), so steps_per_round / (n_envs x team size) = "
                f"{per_copy} steps per copy must exceed the episode length; raise "
                f"steps_per_round or lower n_envs",
                RuntimeWarning,
                stacklevel=4,
            )
        metrics.update(elo=round(self.elo.rating(name), 3))
        metrics.update(
            round=rnd,
            team=team,
            population=pop,
            version=new_versions[-1],
            timesteps=res.timesteps,
            seconds=res.seconds,
        )
        learners = dict(self._learner_ckpts)
        learners[name] = res.checkpoint
        self._learner_ckpts = learners
        self._learner_hashes[name] = res.hashes
        self._pool_states[name] = res.pool_state
        episodes = [
            EpisodeRow(
                rnd,
                team,
                pop,
                res.start_version,
                o["opponents"],
                o["winner"],
                o["length"],
                o["returns"],
                o["timesteps"],
            )
            for o in outcomes
        ]
        if res.match_rows:  # the online tournament's matches, into the evaluation cache
            from spwrap.evaluation.matches import save_results

            save_results(self.store, res.match_env, [row[1:] for row in res.match_rows])
        with self.store.transaction() as conn:
            self.store.add_episodes(episodes, conn)
            self.store.add_picks(res.picks, conn)
            self.store.complete_phase(
                rnd,
                team,
                pop,
                seq,
                utc_now(),
                self._phase_state(learners, new_versions) | {"metrics": metrics},
                conn,
            )
        for o in outcomes:
            count_outcome(self._win[name], o["opponents"], o["winner"] == team)
        if task.live is None:
            self.reporter.advance(
                self.raw.steps_per_round,
                f"round {rnd + 1}/{self.raw.rounds} {team}" + (f" p{pop}" if pop else ""),
            )
        self._log(name, metrics)

    def _initial_versions(self) -> int:
        learners, versions = {}, []
        for (team, pop), slot in self.slots.items():
            tensors, arch = slot.learner.export()
            v = self.archive.add(team, pop, -1, 0, tensors, arch, {"elo": self.elo.initial})
            self.elo.add_version(f"{team}-p{pop}", v.id)
            versions.append(v.id)
            learners[f"{team}-p{pop}"] = self._checkpoint(slot, 0)
        self._pool_states = {f"{t}-p{p}": s.pool.state_dict() for (t, p), s in self.slots.items()}
        with self.store.transaction() as conn:
            self.store.complete_phase(
                -1, "*", 0, 0, utc_now(), self._phase_state(learners, versions), conn
            )
            self.store.set_meta("status", "running", conn)
        self._learner_ckpts = learners
        return 0

    def _resume_point(self) -> dict[str, Any] | None:
        """The state of the last committed phase (with its ``seq``), or ``None`` when no
        phase was committed; versions and learner files of later phases are discarded."""
        last = self.store.last_phase()
        keep: set[str] = set()
        for seq in self.store.phase_seqs():
            keep.update(self.store.phase_state(seq)["versions"])
        self.archive.verify(keep)  # every committed version, before anything is changed
        self.archive.discard_after(keep)
        if last is None:  # killed before its first phase: it starts again from nothing
            self._prune_checkpoints(set())
            shutil.rmtree(self.run_dir / "tb", ignore_errors=True)
            self._metrics_path.unlink(missing_ok=True)
            return None
        state = self.store.phase_state(last["seq"])
        for name, rel in state["learners"].items():
            inside(self.run_dir, rel, ("learners",), f"learner checkpoint {name}")
        return state | {"seq": int(last["seq"])}

    def _rebuild_metrics(self) -> None:
        """``metrics.csv`` from the committed phases: a run killed between a commit and the
        row it appends, or after the row of a phase it then lost, reads as an uninterrupted
        one."""
        rows = []
        for seq in self.store.phase_seqs():
            state = self.store.phase_state(seq)
            if seq == 0:
                continue
            if "metrics" not in state:  # a run made before phases kept their metrics
                return
            rows.append(state["metrics"])
        buf = io.StringIO(newline="")
        w = csv.DictWriter(buf, fieldnames=METRIC_FIELDS)
        w.writeheader()
        for m in rows:
            w.writerow({k: m.get(k) for k in METRIC_FIELDS})
        atomic_write(self._metrics_path, buf.getvalue().encode())

    def _log(self, name: str, metrics: dict[str, Any]) -> None:
        """The phase's metrics: to TensorBoard (``selfplay/*``, at the learner's timesteps),
        a row of ``metrics.csv`` and the reporter."""
        logger = self._tb.get(name)
        if logger is None:
            from stable_baselines3.common.logger import configure

            logger = self._tb[name] = configure(str(self.run_dir / "tb" / name), ["tensorboard"])
        for key in ("win_rate", "draw_rate", "mean_reward", "mean_ep_length", "episodes", "elo"):
            logger.record(f"selfplay/{key}", metrics[key])
        logger.record("selfplay/round", metrics["round"])
        logger.dump(step=metrics["timesteps"])
        new = not self._metrics_path.exists()
        with open(self._metrics_path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=METRIC_FIELDS)
            if new:
                w.writeheader()
            w.writerow({k: metrics[k] for k in METRIC_FIELDS})
        self.reporter.phase_done(metrics)

    def close(self) -> None:
        for slot in getattr(self, "slots", {}).values():
            slot.venv.close()
        for logger in getattr(self, "_tb", {}).values():
            logger.close()
        store = getattr(self, "store", None)
        if store is not None:
            store.close()
        self.lock.release()

    def summary(self, seconds: float) -> dict[str, Any]:
        store = RunStore(self.run_dir / "run.db")
        try:
            versions = store.versions()
            episodes = store.episodes()
            last: dict[str, dict[str, Any]] = {}
            if self._metrics_path.exists():
                with open(self._metrics_path) as f:
                    for row in csv.DictReader(f):
                        last[row["team"]] = row
        finally:
            store.close()
        return {
            "run_dir": str(self.run_dir),
            "seconds": round(seconds, 2),
            "rounds": self.raw.rounds,
            "versions": len(versions),
            "episodes": len(episodes),
            "teams": {
                t: {
                    "versions": sum(v.team == t for v in versions),
                    "last_win_rate": float(last[t]["win_rate"]) if t in last else None,
                    "last_mean_ep_length": float(last[t]["mean_ep_length"]) if t in last else None,
                }
                for t in self.team_order
            },
        }
