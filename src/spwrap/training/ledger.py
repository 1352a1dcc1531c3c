"""What a run has committed, and committing more of it.

The :class:`Ledger` keeps, by seat name (``<team>-p<pop>``), what the last committed phase
left: each learner's checkpoint and the sha256 of its files, its opponent pool's state and
its wins against each opponent version; and the online Elo of every learner. It is the
phase state each phase row of ``run.db`` holds, so a resume starts exactly there. It writes
the initial versions (phase 0) and then each phase's result: version rows (with the Elo
replayed outcome by outcome up to each version), then the episodes, picks, the online
tournament's matches and the phase state in one transaction.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterable
from dataclasses import replace
from typing import Any

from spwrap.evaluation.ratings.elo import OnlineElo
from spwrap.policies.outcomes import WinStats, count_outcome, summarize, win_stats
from spwrap.policies.pool import ENSEMBLE_SEP
from spwrap.storage.archive import Archive, utc_now
from spwrap.storage.store import EpisodeRow, RunStore
from spwrap.training.phase import PhaseResult, PhaseTask
from spwrap.training.seats import Seat


class Ledger:
    """The committed state of a run (see the module docstring).

    Args:
        store: the run's store, open for writing.
        archive: the run's archive.
        elo: the online Elo (its ``k`` from the config).
        steps_per_round: the run's ``steps_per_round`` (for the no-episode warning).
    """

    def __init__(
        self, store: RunStore, archive: Archive, elo: OnlineElo, steps_per_round: int
    ) -> None:
        self.store = store
        self.archive = archive
        self.elo = elo
        self.steps_per_round = steps_per_round
        self.checkpoints: dict[str, str] = {}  # name -> checkpoint, relative to the run
        self.files: dict[str, dict[str, str]] = {}  # name -> {file: sha256}
        self.pools: dict[str, dict[str, Any]] = {}  # name -> the pool's state_dict
        self.win: dict[str, WinStats] = {}  # name -> wins and games per opponent version

    def phase_state(self, versions: list[str]) -> dict[str, Any]:
        """The state a phase row holds, with the ``versions`` that phase made."""
        return {
            "learners": dict(self.checkpoints),
            "learner_files": {n: self.files[n] for n in self.checkpoints if n in self.files},
            "versions": versions,
            "elo": self.elo.state_dict(),
            "pools": dict(self.pools),
        }

    def restore(self, state: dict[str, Any], names: Iterable[str]) -> None:
        """Take the checkpoints, file hashes and Elo of a committed phase's ``state`` (the
        seats ``names`` were built from it, every file checked)."""
        self.files = {n: dict(state["learner_files"][n]) for n in names}
        self.checkpoints = dict(state["learners"])
        self.elo.load_state_dict(state.get("elo", {}))

    def track(self, seat: Seat) -> None:
        """Start from ``seat``'s pool state and win statistics, as built."""
        self.pools[seat.name] = seat.pool.state_dict()
        self.win[seat.name] = seat.pool.win_stats

    def win_stats(self, team: str, pop: int) -> WinStats:
        """Learner wins and games against each opponent version, from committed episodes."""
        return win_stats(self.store.episode_opponents(team, pop), team)

    def commit_initial(
        self, seats: Iterable[Seat], checkpoint: Callable[[Seat, int], tuple[str, dict[str, str]]]
    ) -> None:
        """Phase 0: every seat's first export as its version 0 and its first checkpoint."""
        versions = []
        for seat in seats:
            tensors, arch = seat.learner.export()
            elo = {"elo": self.elo.initial}
            v = self.archive.register(
                self.archive.write(seat.team, seat.population, -1, 0, tensors, arch, elo)
            )
            self.elo.add_version(seat.name, v.id)
            versions.append(v.id)
            self.checkpoints[seat.name], self.files[seat.name] = checkpoint(seat, 0)
            self.pools[seat.name] = seat.pool.state_dict()
        with self.store.transaction() as conn:
            self.store.complete_phase(-1, "*", 0, 0, utc_now(), self.phase_state(versions), conn)
            self.store.set_meta("status", "running", conn)

    def commit(self, task: PhaseTask, res: PhaseResult) -> dict[str, Any]:
        """Commit one phase; return its metrics (the row of ``metrics.csv``)."""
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
        metrics: dict[str, Any] = dict(summarize(outcomes, team))
        if not outcomes:
            per_copy = self.steps_per_round // res.n_envs
            warnings.warn(
                f"round {rnd} {team}: no episode finished. Each phase starts fresh episodes, "
                f"so steps_per_round / (n_envs x team size) = {per_copy} steps per copy must "
                f"exceed the episode length; raise steps_per_round or lower n_envs",
                RuntimeWarning,
                stacklevel=5,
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
        self.checkpoints = {**self.checkpoints, name: res.checkpoint}
        self.files[name] = res.hashes
        self.pools[name] = res.pool_state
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
            from spwrap.evaluation.engine import save_results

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
                self.phase_state(new_versions) | {"metrics": metrics},
                conn,
            )
        for o in outcomes:
            count_outcome(self.win[name], o["opponents"], o["winner"] == team)
        return metrics
