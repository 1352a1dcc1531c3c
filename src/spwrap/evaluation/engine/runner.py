"""The runner: plays many matches at once in one batched set of env copies.

:class:`MatchRunner` reads what the cache (:mod:`.cache`) already holds, plays only the
missing episodes, and stores them. It plays them in one batched set of env copies, with ONE
``act()`` call per distinct policy per step across every copy: on the pack's batched core
when it has one (:func:`~.batched_runner.play_batched_episodes`, ``batched=True``), else a
:class:`~spwrap.env.copies.EnvCopy` per copy, all copies stepped together
(:func:`~.copy_runner.play_episodes`), as :class:`~spwrap.env.vec.selfplay.SelfPlayVecEnv` does in training. With workers (``executor=local|ray``,
:mod:`.workers`) the episodes still to play are split into one :class:`MatchShare` per
worker; each worker opens the run(s) read-only, plays its share and returns the outcomes,
and this process, the one writer, stores them in the cache: the same rows, under the same
keys, as when every episode is played here.

Example:
    >>> run = EvalRun("runs/toy")  # doctest: +SKIP
    >>> pred, prey = run.latest("predator"), run.latest("prey")
    >>> [res] = MatchRunner(run.env).play([MatchSpec((pred, prey), episodes=3)], [run])
    >>> res.score("predator")
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Mapping, Sequence
from contextlib import ExitStack, closing
from dataclasses import dataclass
from typing import Any

import numpy as np

from spwrap.env.opponents import EpisodeNoise
from spwrap.errors import ConfigError, RunStateError, TeamSpecError
from spwrap.evaluation.engine.batched_runner import has_batched_core, play_batched_episodes
from spwrap.evaluation.engine.cache import best_stored, save_results
from spwrap.evaluation.engine.copy_runner import EpisodesToPlay, PolicyFor, play_episodes
from spwrap.evaluation.engine.evalrun import EnvContext, EvalRun
from spwrap.evaluation.engine.match_types import EpisodeOutcome, MatchResult, MatchSpec, Player
from spwrap.evaluation.engine.workers import Workers, current_workers
from spwrap.executors.tasks import TaskFailed
from spwrap.plugins.envpack import Opponent
from spwrap.policies.frozen import FrozenPolicy


def policies_of(runs: Mapping[str, EvalRun]) -> PolicyFor:
    """The :data:`PolicyFor` of matches between versions of ``runs`` (run dir -> run): each
    version's policy loaded once; a reference made by its run (:meth:`EvalRun.policy`)."""
    policies: dict[tuple[str, str], Opponent] = {}

    def policy(p: Player, seed: int, deterministic: bool) -> Opponent:
        if p.reference:
            return runs[p.run].reference_policy(p, seed, deterministic)
        pol = policies.get((p.run, p.version))
        if pol is None:
            pol = policies[(p.run, p.version)] = runs[p.run].policy(p)
        if deterministic or not isinstance(pol, FrozenPolicy):
            return pol
        # sampled actions: this episode's own noise (seed + k, the player's team), so an
        # episode plays the same whichever episodes share its batch or worker
        return EpisodeNoise(pol, np.random.default_rng([seed, zlib.crc32(p.team.encode())]))

    return policy


@dataclass(frozen=True)
class MatchShare:
    """One worker's share of the episodes of a :meth:`MatchRunner.play` (plain data)."""

    env_dir: str
    fingerprint: str
    run_dirs: tuple[str, ...]
    specs: tuple[MatchSpec, ...]
    episodes: tuple[tuple[int, int], ...]
    n_envs: int
    #: the evaluation overrides of the env's parameters (the workers apply them too)
    env_overrides: dict[str, Any] | None = None
    #: play on the pack's batched core (:mod:`.batched_runner`), as the driver decided
    batched: bool = False


def play_share(share: MatchShare) -> tuple[dict[tuple[int, int], EpisodeOutcome], int] | TaskFailed:
    """On a worker: open the runs read-only, play the share, return its outcomes by
    ``(spec index, episode index)`` and the env steps; store nothing."""
    try:
        with ExitStack() as stack:
            runs = {
                d: stack.enter_context(EvalRun(d, env=share.env_overrides)) for d in share.run_dirs
            }
            env = runs[share.env_dir].env
            if env.fingerprint != share.fingerprint:
                raise RunStateError(
                    f"{share.env_dir}/config.yaml changed while the matches "
                    f"were played; run the command again"
                )
            play = play_batched_episodes if share.batched else play_episodes
            work = EpisodesToPlay(env, share.specs, share.episodes, policies_of(runs), share.n_envs)
            new, steps = play(work)
        return {(i, k): o for i, eps in new.items() for k, o in eps.items()}, steps
    except Exception as exc:
        return TaskFailed.of(exc)


#: Episodes played between two writes of the match cache (when ``play`` saves): an
#: interrupted tournament, gauntlet or crosstest keeps every episode up to the last write.
SAVE_EVERY = 2048


def _offset(on_episode: Callable[[int], None], base: int) -> Callable[[int], None]:
    return lambda n: on_episode(base + n)


class MatchRunner:
    """Plays matches in one batched set of env copies.

    Args:
        env: the env every match is played on.
        n_envs: env copies stepped together (at most one per pending episode).
        workers: play the episodes on these workers (:class:`Workers` or an executor of
            :mod:`spwrap.executors`) instead of in this process; results and cache rows are
            the same. Default: those of the enclosing :func:`playing_on`, else none.
        batched: play on the pack's batched core (:mod:`.batched_runner`) when it has one
            and every ``env.wrappers`` entry has a batched equivalent (else, with the
            notice training gives, on per-copy envs); ``False``: per-copy envs. The two
            paths agree within float tolerance only, so their matches are cached apart
            (:meth:`~.evalrun.EnvContext.match_fingerprint`).

    A fault of the env (an exception, the old gym API, a wrong shape, with
    ``env.check_finite`` a NaN or inf) is an :class:`~spwrap.errors.EnvError` of one line that
    names the copy, the step, the match's versions and the episode. ``play`` writes the
    cache every :data:`SAVE_EVERY` episodes: what was played before the last write is kept
    (the same command goes on from there), nothing after it.
    """

    def __init__(
        self, env: EnvContext, n_envs: int = 64, workers: Any = None, batched: bool = True
    ) -> None:
        if n_envs < 1:
            raise ConfigError(f"n_envs={n_envs}: must be at least 1")
        self.env = env
        self.n_envs = n_envs
        self.workers = workers if workers is not None else current_workers()
        self.batched = batched
        self._on_core: bool | None = None
        self.env_steps = 0
        self.episodes_played = 0
        #: ``(run dir, key, spec, outcomes)`` of the rows ``play(save=False)`` did not store
        self.unsaved: list[tuple[str, str, MatchSpec, list[EpisodeOutcome]]] = []

    @property
    def on_core(self) -> bool:
        """Whether the matches are played on the pack's batched core (decided once)."""
        if self._on_core is None:
            self._on_core = bool(self.batched) and has_batched_core(self.env)
        return self._on_core

    @property
    def fingerprint(self) -> str:
        """The env's part of the cache keys of this runner's matches (and of its rows)."""
        return self.env.match_fingerprint(self.on_core)

    def play(
        self,
        specs: Sequence[MatchSpec],
        runs: Sequence[EvalRun],
        on_episode: Callable[[int], None] | None = None,
        save: bool = True,
    ) -> list[MatchResult]:
        """Play (or read from the cache) every match in ``specs``.

        Args:
            specs: the matches.
            runs: the runs whose versions play; a match is looked up in, and written to, the
                ``run.db`` of every run that owns one of its players.
            on_episode: called with the number of episodes finished so far (progress).
            save: store the new episodes in the cache; with ``False`` they are kept in
                :attr:`unsaved` for the caller to store (a training worker, whose driver
                is the run's one writer).
        """
        fp = self.fingerprint  # the keys; self.env.fingerprint names the env itself
        by_dir = {str(r.dir): r for r in runs}
        for s in specs:
            teams = sorted(p.team for p in s.players)
            if teams != sorted(self.env.teams):
                raise TeamSpecError(
                    f"a match needs one player per team {sorted(self.env.teams)}; got {teams}"
                )
            if s.episodes < 1:
                raise ConfigError(f"episodes={s.episodes}: must be at least 1")
            for p in s.players:
                if p.run not in by_dir:
                    raise RunStateError(f"version {p.version} belongs to {p.run}, not opened")
        # identical matches asked twice are played once, as long as the longest request
        all_specs, all_keys = list(specs), [s.key(fp) for s in specs]
        unique: dict[str, MatchSpec] = {}
        for s, key in zip(all_specs, all_keys):
            if key not in unique or s.episodes > unique[key].episodes:
                unique[key] = s
        keys = list(unique)
        specs = [unique[k] for k in keys]
        have: list[list[EpisodeOutcome]] = []
        for s, key in zip(specs, keys):
            owners = dict.fromkeys(p.run for p in s.players)
            have.append(best_stored([by_dir[d].store for d in owners], key))
        queue = [(i, k) for i, s in enumerate(specs) for k in range(len(have[i]), s.episodes)]
        env_dir = next((d for d, r in by_dir.items() if r.env is self.env), None) or next(
            (d for d, r in by_dir.items() if r.env.fingerprint == self.env.fingerprint), None
        )
        on_workers = self.workers is not None and env_dir is not None
        new: dict[int, dict[int, EpisodeOutcome]] = {}
        # saved every SAVE_EVERY episodes: an interrupted evaluation keeps what it played
        chunk = SAVE_EVERY if save else max(1, len(queue))
        for start in range(0, len(queue), chunk):
            part = queue[start : start + chunk]
            progress = None if on_episode is None else _offset(on_episode, start)
            if on_workers:
                assert env_dir is not None
                now = self._play_on_workers(specs, part, by_dir, env_dir, progress)
            else:
                play = play_batched_episodes if self.on_core else play_episodes
                work = EpisodesToPlay(
                    self.env, specs, part, policies_of(by_dir), self.n_envs, progress
                )
                now, steps = play(work)
                self.env_steps += steps
            for i, eps in now.items():
                new.setdefault(i, {}).update(eps)
            self.episodes_played += sum(len(eps) for eps in now.values())
            if save:
                for run_dir, rows in self._rows(specs, keys, have, new, now).items():
                    save_results(by_dir[run_dir].store, fp, rows)
        if not save:
            for run_dir, rows in self._rows(specs, keys, have, new, new).items():
                self.unsaved.extend((run_dir, *row) for row in rows)
        stored = {
            key: (
                have[i] + [new.get(i, {})[k] for k in sorted(new.get(i, {}))],
                len(new.get(i, {})),
            )
            for i, key in enumerate(keys)
        }
        results, counted = [], set()
        for s, key in zip(all_specs, all_keys):
            outcomes, played = stored[key]
            results.append(
                MatchResult(s, outcomes[: s.episodes], played=0 if key in counted else played)
            )
            counted.add(key)
        return results

    @staticmethod
    def _rows(
        specs: Sequence[MatchSpec],
        keys: Sequence[str],
        have: Sequence[list[EpisodeOutcome]],
        new: dict[int, dict[int, EpisodeOutcome]],
        touched: Mapping[int, Any],
    ) -> dict[str, list[tuple[str, MatchSpec, list[EpisodeOutcome]]]]:
        """The cache rows (all outcomes so far) of the matches in ``touched``, per run that
        owns one of their players."""
        writes: dict[str, list[tuple[str, MatchSpec, list[EpisodeOutcome]]]] = {}
        for i in sorted(touched):
            outcomes = have[i] + [new[i][k] for k in sorted(new[i])]
            for run_dir in dict.fromkeys(p.run for p in specs[i].players):
                writes.setdefault(run_dir, []).append((keys[i], specs[i], outcomes))
        return writes

    def _play_on_workers(
        self,
        specs: Sequence[MatchSpec],
        queue: Sequence[tuple[int, int]],
        by_dir: dict[str, EvalRun],
        env_dir: str,
        on_episode: Callable[[int], None] | None,
    ) -> dict[int, dict[int, EpisodeOutcome]]:
        """Split ``queue`` into one contiguous share per worker, play the shares there and
        gather the outcomes (each episode's outcome depends only on its match and index)."""
        ex = self.workers.executor if isinstance(self.workers, Workers) else self.workers
        n = max(1, min(len(queue), int(ex.max_parallel)))
        bounds = [len(queue) * j // n for j in range(n + 1)]
        shares, maps = [], []
        for j in range(n):
            part = queue[bounds[j] : bounds[j + 1]]
            local = list(dict.fromkeys(i for i, _ in part))  # spec indices, in order
            index = {i: li for li, i in enumerate(local)}
            share_specs = tuple(specs[i] for i in local)
            runs = tuple(dict.fromkeys([env_dir, *(p.run for s in share_specs for p in s.players)]))
            shares.append(
                MatchShare(
                    env_dir,
                    self.env.fingerprint,
                    runs,
                    share_specs,
                    tuple((index[i], k) for i, k in part),
                    min(self.n_envs, len(part)),
                    self.env.overrides,
                    self.on_core,
                )
            )
            maps.append(local)
        new: dict[int, dict[int, EpisodeOutcome]] = {}
        done = 0
        with closing(ex.map(play_share, shares)) as results:  # a failure stops the others
            for j, res in results:
                if isinstance(res, TaskFailed) and res.raised:
                    raise res.error("on a match worker")
                if isinstance(res, TaskFailed):
                    raise RunStateError(
                        f"a match worker failed: {res.message.rstrip('.')}; "
                        f"run the command again (it goes on from the episodes "
                        f"already stored)"
                    )
                outcomes, steps = res
                for (li, k), o in outcomes.items():
                    new.setdefault(maps[j][li], {})[k] = o
                self.env_steps += steps
                done += len(outcomes)
                if on_episode is not None:
                    on_episode(done)
        return new
