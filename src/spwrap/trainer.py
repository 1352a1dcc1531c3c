"""The alternating self-play loop.

For each round, for each team in ``team_order``, for each population: train
``steps_per_round`` learner timesteps against opponents drawn from the archive, save
``save_every`` versions, and commit the phase (episodes, picks, sampler state, learner
checkpoint) in one transaction. A killed run resumes after its last committed phase.
"""

from __future__ import annotations

import csv
import errno
import io
import json
import os
import shutil
import sqlite3
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import set_random_seed

from spwrap.archive import Archive, atomic_write, utc_now
from spwrap.backends import check_spaces
from spwrap.batched import BatchedSelfPlayVecEnv
from spwrap.sb3 import SB3Learner
from spwrap.config import ResolvedConfig, dump_yaml
from spwrap.lock import RunLock
from spwrap.trust import inside
from spwrap.evaluation.ratings import OnlineElo
from spwrap.errors import (ConfigError, EnvError, RunStateError, SpwrapError, TeamSpecError,
                           nearest)
from spwrap.match import as_env_error, describe_exception, make_pack_env
from spwrap.pool import ENSEMBLE_SEP, ArchivePool
from spwrap.selfplay import SelfPlayVecEnv
from spwrap.store import EpisodeRow, RunStore
from spwrap.teams import TeamSpec

METRIC_FIELDS = ["round", "team", "population", "version", "timesteps", "episodes", "win_rate",
                 "draw_rate", "mean_reward", "mean_ep_length", "elo", "seconds"]


def config_identity(cfg: ResolvedConfig) -> dict[str, Any]:
    """What makes a run this run: the resolved config less the keys resume may change
    (``rounds``, ``check_finite``) and ``run_dir`` (a run may be moved or copied)."""
    from spwrap.api import RESUMABLE_KEYS

    d = json.loads(json.dumps(cfg.as_dict()))
    for key in (*RESUMABLE_KEYS, "run_dir"):
        d.pop(key, None)
    return d


def _flatten(tree: Any, prefix: str = "") -> dict[str, str]:
    if isinstance(tree, dict):
        out: dict[str, str] = {}
        for k, v in tree.items():
            out |= _flatten(v, f"{prefix}.{k}" if prefix else str(k))
        return out
    return {prefix: json.dumps(tree, sort_keys=True)}


class Reporter(Protocol):
    """Receives progress; the CLI shows it with rich, the library default ignores it."""

    def start(self, total_steps: int, done_steps: int) -> None: ...
    def advance(self, steps: int, description: str) -> None: ...
    def phase_done(self, metrics: dict[str, Any]) -> None: ...
    def stop(self) -> None: ...


class SilentReporter:
    def start(self, total_steps: int, done_steps: int) -> None: pass
    def advance(self, steps: int, description: str) -> None: pass
    def phase_done(self, metrics: dict[str, Any]) -> None: pass
    def stop(self) -> None: pass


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
        return {"episodes": 0, "win_rate": float("nan"), "draw_rate": float("nan"),
                "mean_reward": float("nan"), "mean_ep_length": float("nan")}
    return {
        "episodes": n,
        "win_rate": float(np.mean([o["winner"] == team for o in outcomes])),
        "draw_rate": float(np.mean([o["winner"] is None for o in outcomes])),
        "mean_reward": float(np.mean([o["returns"][team] for o in outcomes])),
        "mean_ep_length": float(np.mean([o["length"] for o in outcomes])),
    }


class Trainer:
    """Builds every learner of a run and trains them in turn.

    Args:
        cfg: the resolved config.
        reporter: where progress goes.
        resume: continue the run in ``cfg.run_dir`` instead of starting one.
    """

    def __init__(self, cfg: ResolvedConfig, reporter: Reporter | None = None,
                 resume: bool = False) -> None:
        self.cfg = cfg
        self.raw = cfg.raw
        self.reporter = reporter or SilentReporter()
        self.run_dir = Path(cfg.run_dir)
        self.resuming = resume
        self._created_dir = False
        self._existing: set[str] = set()
        self.pack = cfg.env.item
        self.env_params = cfg.env.params
        self.teams = self._resolve_teams()
        self.team_order = self._team_order()
        self.lock = RunLock(self.run_dir)
        self._prepare_dir()  # takes the lock and opens the store
        self.archive = Archive(self.run_dir, self.store, cache_size=self.raw.opponent_cache)
        self.slots: dict[tuple[str, int], Slot] = {}
        self.population_size = self._population_size()
        self.sampler_params = self._sampler_params()
        self._learner_ckpts: dict[str, str] = {}
        self._learner_hashes: dict[str, dict[str, str]] = {}  # name -> {file: sha256}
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
                raise RunStateError(f"{d} is not a spwrap run (no run.db); start one with "
                                    f"spwrap run")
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
            raise RunStateError(f"run directory {d} already holds a run; continue it with "
                                f"'spwrap resume {d}' or choose another run_dir=")
        self._created_dir = not d.exists()
        self._existing = set(os.listdir(d)) if d.is_dir() else set()
        try:
            d.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RunStateError(f"cannot create run directory {d}: {exc.strerror}") from None
        self.lock.acquire()
        if (d / "run.db").exists():  # another process made it between our check and the lock
            self.lock.release()
            raise RunStateError(f"run directory {d} already holds a run; continue it with "
                                f"'spwrap resume {d}' or choose another run_dir=")
        try:
            # run.db is made under another name and renamed last: a folder that has a
            # run.db also has its schema, its config in meta and its config.yaml.
            new = d / ".run.db.new"
            for leftover in (new, d / ".run.db.new-wal", d / ".run.db.new-shm"):
                leftover.unlink(missing_ok=True)
            store = RunStore(new)
            store.set_meta("config", config_identity(self.cfg))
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
        now = config_identity(self.cfg)
        if stored is None:  # a run made before spwrap kept its config in run.db
            self.store.set_meta("config", now)
            return
        old, new = _flatten(stored), _flatten(now)
        # A key the stored config lacks was added to spwrap since, with its default: not an
        # edit. (A key that no longer exists fails validation before this.)
        keys = sorted(k for k in old if old[k] != new.get(k, old[k]) or k not in new)
        if keys:
            shown = "; ".join(f"{k}: {old.get(k, '(unset)')} -> {new.get(k, '(unset)')}"
                              for k in keys[:4]) + ("; ..." if len(keys) > 4 else "")
            raise RunStateError(
                f"{self.run_dir}/config.yaml differs from the config the run was started with "
                f"({shown}); resume refuses, since only rounds= may change (spwrap resume RUN "
                f"rounds=N): restore config.yaml, or start a new run with the new settings")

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
                raise TeamSpecError(f"teams.{t}: no such team; teams: "
                                    + ", ".join(nearest(t, teams)))
        return teams

    def _team_order(self) -> list[str]:
        order = self.raw.team_order or list(self.teams)
        bad = [t for t in order if t not in self.teams]
        if bad or sorted(set(order)) != sorted(self.teams) or len(order) != len(self.teams):
            raise ConfigError(f"team_order={order} must list each team once: "
                              + ", ".join(self.teams))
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
                    raise ConfigError(f"sampler.scripted: env pack {self.pack.name!r} has no bot "
                                      f"{name!r}; it has: "
                                      + (", ".join(nearest(name, factories)) or "none"))
                bots[name] = factories[name](team, probe.observation_space(agent),
                                             probe.action_space(agent), seed)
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
                raise EnvError(f"env pack {self.pack.name!r} could not make its batched core of "
                               f"{self.raw.n_envs} copies: it raised "
                               f"{describe_exception(exc)}") from exc
        if core is not None:
            return BatchedSelfPlayVecEnv(core, self.teams, team, pool, switch=self.raw.switch,
                                         deterministic_opponents=self.raw.deterministic_opponents,
                                         check_finite=self.raw.check_finite)
        return SelfPlayVecEnv([self.make_env] * self.raw.n_envs, self.teams, team, pool,
                              outcome=self.pack.outcome, switch=self.raw.switch,
                              deterministic_opponents=self.raw.deterministic_opponents,
                              check_finite=self.raw.check_finite)

    def _algo(self, team: str) -> Any:
        return self.cfg.team_algos.get(team, self.cfg.algo)

    def _chunks(self) -> Iterator[int]:
        """The learner steps between two saved versions of a phase (``save_every`` chunks)."""
        n, k = self.raw.steps_per_round, self.raw.save_every
        return (n // k + (1 if i < n % k else 0) for i in range(k))

    def _steps_hint(self) -> int:
        """The smallest chunk: a PPO rollout left unset shrinks to fit it."""
        return self.raw.steps_per_round // self.raw.save_every

    def build(self, checkpoints: dict[str, str] | None = None,
              hashes: dict[str, dict[str, str]] | None = None) -> None:
        """Create the env copies, opponent pools and learners of every (team, population).

        Args:
            checkpoints: ``"<team>-p<pop>"`` -> learner checkpoint (relative to the run) to
                load instead of making new learners (resume).
            hashes: ``"<team>-p<pop>"`` -> {file relative to the run: sha256} of every file
                of that checkpoint, as the phase state recorded them; each file is checked
                before it is read.
        """
        seed = self.raw.seed
        self._check_memory()
        for ti, team in enumerate(self.team_order):
            algo = self._algo(team)
            for pop in range(self.population_size):
                name = f"{team}-p{pop}"
                lseed = (seed + pop) % 2**32  # learner i is seeded seed + i
                opp_teams = [t for t in self.team_order if t != team]
                spec = self.cfg.sampler.item
                samplers = {t: spec.make(self.sampler_params) for t in opp_teams}
                rngs = {t: np.random.default_rng([seed, ti, pop, self.team_order.index(t)])
                        for t in opp_teams}
                pool = ArchivePool(self.archive, samplers, rngs, learner_team=team,
                                   population=pop, bots={t: self._bots(t, lseed)
                                                         for t in opp_teams},
                                   evaluator=self._evaluator(team, pop))
                pool.win_stats = self._win_stats(team, pop)
                venv = self.make_venv(team, pool)
                try:
                    check_spaces(algo.name, venv.action_space, team)
                    if checkpoints is None:
                        learner = algo.item.make_learner(venv, algo.params, lseed, team=team,
                                                         steps_hint=self._steps_hint())
                    else:
                        learner = algo.item.load_learner(
                            self.run_dir / checkpoints[name], venv, algo.params, lseed,
                            team=team, steps_hint=self._steps_hint(),
                            hashes=(hashes or {}).get(name))
                except Exception:
                    venv.close()
                    raise
                learner.set_tensorboard(self.run_dir / "tb" / name)
                self.slots[(team, pop)] = Slot(team, pop, algo.name, venv, pool, learner)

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
        """Save the slot's learner as ``learners/<team>-p<pop>-s<seq>.safetensors`` (+ ``.json``,
        + ``.buffer.safetensors`` for SAC); return that path, relative to the run. The sha256
        of each file is kept for the next phase state (:meth:`_phase_state`)."""
        name = f"{slot.team}-p{slot.population}"
        rel = Path("learners") / f"{name}-s{seq:05d}.safetensors"
        hashes = slot.learner.save(self.run_dir / rel, root=self.run_dir)  # atomic, no pickle
        self._learner_hashes[name] = hashes
        return rel.as_posix()

    def _prune_checkpoints(self, keep: set[str]) -> None:
        """Delete every learner file whose stem (``<team>-p<pop>-s<seq>``, shared by the
        ``.safetensors``, ``.json`` and ``.buffer.safetensors`` of one checkpoint) no
        committed phase points to; leftovers of older formats and temp files go too."""
        stems = {Path(k).name.split(".")[0] for k in keep}
        folder = self.run_dir / "learners"
        if not folder.is_dir():  # killed before the first checkpoint was written
            return
        for p in folder.iterdir():
            if p.name.split(".")[0] not in stems:
                p.unlink(missing_ok=True)

    @staticmethod
    def _count(stats: dict[str, dict[str, tuple[int, int]]], opponents: dict[str, str],
               won: bool) -> None:
        for team, label in opponents.items():
            for vid in label.split(ENSEMBLE_SEP):
                wins, games = stats.setdefault(team, {}).get(vid, (0, 0))
                stats[team][vid] = (wins + int(won), games + 1)

    def _win_stats(self, team: str, pop: int) -> dict[str, dict[str, tuple[int, int]]]:
        """Learner wins and games against each opponent version, from committed episodes."""
        stats: dict[str, dict[str, tuple[int, int]]] = {}
        for row in self.store.conn.execute(
                "SELECT opponents, winner FROM episodes WHERE team = ? AND population = ?",
                (team, pop)):
            self._count(stats, json.loads(row["opponents"]), row["winner"] == team)
        return stats

    def _evaluator(self, team: str, pop: int) -> Callable[[str, list[str], int], dict[str, float]]:
        def evaluate(opp_team: str, version_ids: list[str], episodes: int) -> dict[str, float]:
            return self.evaluate_learner(team, pop, opp_team, version_ids, episodes)

        return evaluate

    def evaluate_learner(self, team: str, pop: int, opp_team: str, version_ids: list[str],
                         episodes: int) -> dict[str, float]:
        """The online master tournament of the competitive sampler: the learner's newest
        version against each of ``version_ids`` (the other teams by their newest), played as
        cached matches of the evaluation engine; version id -> the learner's win rate."""
        from spwrap.evaluation.matches import EvalRun, MatchRunner, MatchSpec

        with EvalRun.open(self.run_dir) as run:
            others = {t: run.player(self.archive.latest(t)) for t in self.team_order
                      if t not in (team, opp_team)}
            me = run.player(self.archive.latest(team, pop))
            specs = [MatchSpec((me, run.player(self.archive.get(vid)), *others.values()),
                               episodes=episodes, seed=self.raw.seed) for vid in version_ids]
            results = MatchRunner(run.env, n_envs=min(64, episodes * len(specs))).play(specs, [run])
        return {vid: res.win_rate(team) for vid, res in zip(version_ids, results)}

    def _phase_state(self, learners: dict[str, str], versions: list[str]) -> dict[str, Any]:
        files = self._learner_hashes
        return {"learners": learners,
                "learner_files": {n: files[n] for n in learners if n in files},
                "versions": versions, "elo": self.elo.state_dict(),
                "pools": {f"{t}-p{p}": s.pool.state_dict() for (t, p), s in self.slots.items()}}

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
            return RunStateError(f"disk full while writing {where or self.run_dir}: the new "
                                 f"run was removed; free some space and start it again")
        return RunStateError(f"disk full while writing {where or self.run_dir}: the run keeps "
                             f"every phase committed before; free some space and continue "
                             f"with spwrap resume {self.run_dir}")

    def _start(self) -> int:
        """Build every learner, from the last committed phase when resuming; return the
        number of phases done."""
        state = self._resume_point() if self.resuming else None
        if state is None:  # a new run, or one killed before its first committed phase
            self.build()
            return self._initial_versions()
        self.build(state["learners"], state.get("learner_files"))
        # build checked every file against these before loading it
        self._learner_hashes = {f"{t}-p{p}": dict(state["learner_files"][f"{t}-p{p}"])
                                for t, p in self.slots}
        for (team, pop), slot in self.slots.items():
            slot.pool.load_state_dict(state["pools"][f"{team}-p{pop}"])
        self._learner_ckpts = dict(state["learners"])
        self.elo.load_state_dict(state.get("elo", {}))
        self.store.set_meta("status", "running")
        self._rebuild_metrics()
        return int(state["seq"])

    def _run(self) -> dict[str, Any]:
        t0 = time.time()
        try:
            done = self._start()
        except BaseException:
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
            for seq, (rnd, team, pop) in enumerate(self.phases(done), start=done + 1):
                self._phase(seq, rnd, self.slots[(team, pop)])
            self.store.set_meta("status", "complete")
        finally:
            self.reporter.stop()
            self.close()
        return self.summary(time.time() - t0)

    def _initial_versions(self) -> int:
        learners, versions = {}, []
        for (team, pop), slot in self.slots.items():
            tensors, arch = slot.learner.export()
            v = self.archive.add(team, pop, -1, 0, tensors, arch, {"elo": self.elo.initial})
            self.elo.add_version(f"{team}-p{pop}", v.id)
            versions.append(v.id)
            learners[f"{team}-p{pop}"] = self._checkpoint(slot, 0)
        with self.store.transaction() as conn:
            self.store.complete_phase(-1, "*", 0, 0, utc_now(),
                                      self._phase_state(learners, versions), conn)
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

    def _phase(self, seq: int, rnd: int, slot: Slot) -> None:
        t0 = time.time()
        team, pop = slot.team, slot.population
        start_version = self.archive.latest(team, pop)
        assert start_version is not None
        slot.pool.context = (rnd, team, pop, start_version.id)
        # Every phase starts from fresh episodes and seeds of its own: a resumed run trains
        # exactly as an uninterrupted one (same picks, same episodes, same weights for PPO).
        phase_seed = (self.raw.seed * 100_003 + seq) % 2**32
        set_random_seed(phase_seed)
        slot.learner.model.action_space.seed(phase_seed)
        slot.venv.seed(phase_seed)
        slot.learner.model._last_obs = None  # SB3 resets the env at the next learn()

        def env_fault(exc: Exception) -> EnvError | None:
            """An env fault of this phase as one line: the fault, the phase, what to do."""
            fault = as_env_error(exc)
            if fault is None:
                return None
            who = f"team {team}" + (f" (population {pop})" if self.population_size > 1 else "")
            return EnvError(f"{fault}; in round {rnd}, {who}: the run is kept up to its last "
                            f"committed phase; fix the env and continue with spwrap resume "
                            f"{self.run_dir}")

        try:  # an env fault ends the run; nothing of this phase is committed
            slot.pool.prepare(rnd)
        except Exception as exc:
            if (err := env_fault(exc)) is None:
                raise
            raise err from exc
        desc = f"round {rnd + 1}/{self.raw.rounds} {team}" + (f" p{pop}" if pop else "")
        cb = PhaseCallback(slot, self.raw.switch, lambda n: self.reporter.advance(n, desc))
        new_versions = []
        name = f"{team}-p{pop}"
        for chunk in self._chunks():
            before = len(cb.outcomes)
            try:
                slot.learner.learn(chunk, callback=cb)
            except Exception as exc:
                if (err := env_fault(exc)) is None:
                    raise
                raise err from exc
            tensors, arch = slot.learner.export()
            for o in cb.outcomes[before:]:
                self.elo.record_outcome(name, team, o["opponents"], o["winner"],
                                        sep=ENSEMBLE_SEP)
            m = summarize(cb.outcomes[before:], team) | {"elo": self.elo.rating(name)}
            v = self.archive.add(team, pop, rnd, slot.learner.num_timesteps, tensors, arch, m)
            self.elo.add_version(name, v.id)
            new_versions.append(v.id)
        metrics = summarize(cb.outcomes, team)
        if not cb.outcomes:
            per_copy = self.raw.steps_per_round // slot.venv.num_envs
            warnings.warn(
                f"round {rnd} {team}: no episode finished. Each phase starts fresh episodes "
                f"(as SB3's learn() does), so steps_per_round / (n_envs x team size) = "
                f"{per_copy} steps per copy must exceed the episode length; raise "
                f"steps_per_round or lower n_envs", RuntimeWarning, stacklevel=2)
        metrics.update(elo=round(self.elo.rating(name), 3))
        metrics.update(round=rnd, team=team, population=pop, version=new_versions[-1],
                       timesteps=slot.learner.num_timesteps, seconds=round(time.time() - t0, 3))
        learners = dict(self._learner_ckpts)
        learners[f"{team}-p{pop}"] = self._checkpoint(slot, seq)
        self._learner_ckpts = learners
        episodes = [EpisodeRow(rnd, team, pop, start_version.id, o["opponents"], o["winner"],
                               o["length"], o["returns"], o["timesteps"]) for o in cb.outcomes]
        with self.store.transaction() as conn:
            self.store.add_episodes(episodes, conn)
            self.store.add_picks(slot.pool.take_picks(), conn)
            self.store.complete_phase(rnd, team, pop, seq, utc_now(),
                                      self._phase_state(learners, new_versions)
                                      | {"metrics": metrics}, conn)
        self._prune_checkpoints(set(learners.values()))
        for o in cb.outcomes:
            self._count(slot.pool.win_stats, o["opponents"], o["winner"] == team)
        self._log(slot, metrics)

    def _log(self, slot: Slot, metrics: dict[str, Any]) -> None:
        logger = slot.learner.model.logger
        for key in ("win_rate", "draw_rate", "mean_reward", "mean_ep_length", "episodes", "elo"):
            logger.record(f"selfplay/{key}", metrics[key])
        logger.record("selfplay/round", metrics["round"])
        logger.dump(step=slot.learner.num_timesteps)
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
            "run_dir": str(self.run_dir), "seconds": round(seconds, 2),
            "rounds": self.raw.rounds, "versions": len(versions), "episodes": len(episodes),
            "teams": {t: {"versions": sum(v.team == t for v in versions),
                          "last_win_rate": float(last[t]["win_rate"]) if t in last else None,
                          "last_mean_ep_length": float(last[t]["mean_ep_length"]) if t in last
                          else None} for t in self.team_order},
        }
