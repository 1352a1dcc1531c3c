"""Matches, the unit of evaluation: frozen versions of every team play ``n`` episodes.

A match is keyed by what decides its outcome: the sha256 of each team's weights, the env
(pack name, parameters and teams), the seed and whether the policies act deterministically.
Its episodes are stored in the ``matches`` table of ``run.db``; a match already played is never
played again, and asking for more episodes than are stored plays only the missing ones
(episode ``k`` resets the env with ``seed + k``, so ``n`` episodes are a prefix of ``n + m``).

:class:`MatchRunner` plays many matches at once in one batched set of env copies: a
:class:`~spwrap.envcopy.EnvCopy` per copy, all copies stepped together, and ONE ``act()`` call per
distinct version per step across every copy, as :class:`~spwrap.selfplay.SelfPlayVecEnv` does
in training. With ``workers`` (``executor=local|ray``) the episodes still to play are split
into one share per worker; each worker opens the run(s) read-only (:class:`EvalRun`), plays
its share and returns the outcomes, and this process, the one writer, stores them in the
cache: the same rows, under the same keys, as when every episode is played here.

Example:
    >>> run = EvalRun.open("runs/toy")  # doctest: +SKIP
    >>> pred, prey = run.latest("predator"), run.latest("prey")
    >>> [res] = MatchRunner(run.env).play([MatchSpec((pred, prey), episodes=3)], [run])
    >>> res.score("predator")
"""

from __future__ import annotations

import hashlib
import json
import traceback
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, closing, contextmanager
from contextvars import ContextVar
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pettingzoo import ParallelEnv

from spwrap import errors as _errors
from spwrap.config import ResolvedConfig, load_file, resolve
from spwrap.envcopy import EnvCopy, FixedOpponents, all_finite, make_pack_env, nonfinite_kind
from spwrap.envpack import EnvPack, Opponent
from spwrap.errors import (
    ArchiveError,
    ConfigError,
    EnvError,
    RunStateError,
    SpwrapError,
    TeamSpecError,
    nearest,
)
from spwrap.policies import FrozenPolicy
from spwrap.storage.archive import Archive, utc_now
from spwrap.storage.store import RunStore, VersionInfo
from spwrap.teams import TeamSpec


@dataclass(frozen=True)
class Player:
    """One frozen version as it plays in a match."""

    team: str
    version: str
    sha256: str
    run: str
    round: int = 0
    idx: int = 0
    population: int = 0

    @property
    def label(self) -> str:
        return self.version


@dataclass(frozen=True)
class MatchSpec:
    """What to play: one player per team, ``episodes`` episodes from ``seed``.

    Args:
        players: one :class:`Player` per team of the env.
        episodes: how many episodes.
        seed: episode ``k`` resets the env with ``seed + k``.
        deterministic: the policies act deterministically (final testing, the default).
    """

    players: tuple[Player, ...]
    episodes: int
    seed: int = 0
    deterministic: bool = True

    def key(self, env_fingerprint: str) -> str:
        data = {
            "players": {p.team: p.sha256 for p in self.players},
            "env": env_fingerprint,
            "seed": self.seed,
            "deterministic": self.deterministic,
        }
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()

    def player(self, team: str) -> Player:
        for p in self.players:
            if p.team == team:
                return p
        raise KeyError(team)


@dataclass(frozen=True)
class EpisodeOutcome:
    """One finished evaluation episode: the winner team (None for a draw), length, returns."""

    winner: str | None
    length: int
    returns: dict[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {"winner": self.winner, "length": self.length, "returns": self.returns}


@dataclass
class MatchResult:
    """The outcomes of a match and how many of its episodes were played now (not cached)."""

    spec: MatchSpec
    outcomes: list[EpisodeOutcome]
    played: int = 0

    def win_rate(self, team: str) -> float:
        return float(np.mean([o.winner == team for o in self.outcomes]))

    def draw_rate(self) -> float:
        return float(np.mean([o.winner is None for o in self.outcomes]))

    def score(self, team: str) -> float:
        """Win rate of ``team`` with draws counted as half a win, in [0, 1]."""
        return float(
            np.mean(
                [
                    1.0 if o.winner == team else 0.5 if o.winner is None else 0.0
                    for o in self.outcomes
                ]
            )
        )

    def mean_length(self) -> float:
        return float(np.mean([o.length for o in self.outcomes]))


@dataclass
class EnvContext:
    """The env a run was trained on: how to make it, its teams, who wins, its fingerprint."""

    pack: EnvPack
    params: Any
    teams: dict[str, list[str]]
    #: NaN/inf observations and rewards are errors (the run's ``check_finite``); not part of
    #: the fingerprint: it decides whether a match is played, never its outcome
    check_finite: bool = True

    def make_env(self, render_mode: str | None = None) -> ParallelEnv:
        return make_pack_env(self.pack, self.params, render_mode)

    @property
    def fingerprint(self) -> str:
        return json.dumps(
            {
                "env": self.pack.name,
                "params": self.params.model_dump(mode="json"),
                "teams": self.teams,
            },
            sort_keys=True,
        )

    def outcome(self, result: Any) -> str | None:
        return self.pack.outcome(result)

    def max_length(self) -> int | None:
        """The episode step limit, if the env's parameters name one."""
        for key in ("max_cycles", "max_steps", "max_episode_steps", "episode_steps"):
            value = getattr(self.params, key, None)
            if isinstance(value, int) and value > 0:
                return value
        return None


def load_config(run_dir: Path, registry: Any = None) -> ResolvedConfig:
    """The resolved config of a finished or running run (``RUN/config.yaml``)."""
    from spwrap.registry import get_registry
    from spwrap.trust import no_imports_from

    no_imports_from(run_dir)  # a module shipped inside the run is never imported
    path = run_dir / "config.yaml"
    if not run_dir.exists():
        raise RunStateError(f"run directory {run_dir} does not exist (make a run with spwrap run)")
    if not run_dir.is_dir():
        raise RunStateError(
            f"{run_dir} is a file, not a run directory (give the folder spwrap run printed)"
        )
    missing = [n for n in ("config.yaml", "run.db") if not (run_dir / n).exists()]
    if missing:
        raise RunStateError(
            f"{run_dir} is not a spwrap run: it has no {' and no '.join(missing)}"
            f" (a run holds config.yaml and run.db; make one with spwrap run)"
        )
    if not path.is_file():
        raise RunStateError(
            f"{path} is not a file: the run's config must be the YAML file "
            f"spwrap run wrote; restore it"
        )
    try:
        path.read_bytes().decode("utf-8")
        tree = load_file(path)
    except UnicodeDecodeError as exc:
        raise RunStateError(
            f"{path} is not UTF-8 text (byte {exc.object[exc.start]:#04x} at "
            f"offset {exc.start}); restore the YAML file spwrap run wrote"
        ) from None
    except OSError as exc:
        raise RunStateError(f"cannot read {path}: {exc.strerror}") from None
    except ConfigError as exc:
        raise RunStateError(
            " ".join(
                f"the run's config is broken: {exc}; restore the YAML file spwrap run wrote".split()
            )
        ) from None
    tree["run_dir"] = str(run_dir)
    return resolve(tree, registry or get_registry())


def env_context(cfg: ResolvedConfig) -> EnvContext:
    pack, params = cfg.env.item, cfg.env.params
    cfg_teams = {t: tc.agents for t, tc in cfg.raw.teams.items() if tc.agents}
    spec = TeamSpec(cfg_teams) if cfg_teams else pack.team_spec(params)
    check = bool(getattr(cfg.raw, "check_finite", True))
    env = EnvContext(pack, params, {}, check).make_env()
    try:
        teams = spec.resolve(env.possible_agents)
    finally:
        env.close()
    order = cfg.raw.team_order or list(teams)
    return EnvContext(pack, params, {t: teams[t] for t in order}, check)


class EvalRun:
    """A run opened for evaluation: its config, env, store and archive.

    Args:
        run_dir: the run directory.
        registry: plugins (the process-wide registry by default).
    """

    def __init__(self, run_dir: str | Path, registry: Any = None) -> None:
        self.dir = Path(run_dir).resolve()
        self.cfg = load_config(self.dir, registry)
        self.env = env_context(self.cfg)
        # Reader mode: never takes the trainer's run lock, never creates tables beyond the
        # matches cache, writes only that table (and files under evaluation/ and figures/).
        self.store = RunStore.reader(self.dir / "run.db")
        try:
            self.archive = Archive(self.dir, self.store, cache_size=self.cfg.raw.opponent_cache)
        except BaseException:
            self.store.close()
            raise
        self._spaces: dict[str, tuple[Any, Any]] | None = None

    @classmethod
    def open(cls, run_dir: str | Path, registry: Any = None) -> EvalRun:
        return cls(run_dir, registry)

    def close(self) -> None:
        self.store.close()

    def __enter__(self) -> EvalRun:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    @property
    def teams(self) -> list[str]:
        return list(self.env.teams)

    @property
    def name(self) -> str:
        return self.dir.name

    def check_team(self, team: str) -> str:
        if team not in self.env.teams:
            raise TeamSpecError(
                f"unknown team {team!r} in {self.dir}; teams: "
                + ", ".join(nearest(team, self.env.teams))
            )
        return team

    def versions(self, team: str) -> list[VersionInfo]:
        """Versions of ``team`` in training order (round, then population, then index)."""
        self.check_team(team)
        return sorted(self.archive.versions(team), key=lambda v: (v.round, v.idx, v.population))

    def player(self, v: VersionInfo) -> Player:
        return Player(v.team, v.id, v.sha256, str(self.dir), v.round, v.idx, v.population)

    def _no_versions(self, team: str) -> RunStateError:
        return RunStateError(
            f"{self.dir} has no version of team {team!r} yet: its archive is "
            f"empty (train it with spwrap resume {self.dir})"
        )

    def require_versions(self) -> EvalRun:
        """Raise a one-line :class:`RunStateError` if a team has no version to evaluate."""
        for t in self.teams:
            if not self.versions(t):
                raise self._no_versions(t)
        return self

    def latest(self, team: str) -> Player:
        vs = self.versions(team)
        if not vs:
            raise self._no_versions(team)
        return self.player(vs[-1])

    def resolve_version(self, team: str, ref: str | int) -> Player:
        """A version of ``team`` by id, by index in training order (``-1`` = latest) or
        ``"latest"``."""
        vs = self.versions(team)
        if not vs:
            raise self._no_versions(team)
        if isinstance(ref, str) and ref == "latest":
            return self.player(vs[-1])
        if isinstance(ref, int) or (isinstance(ref, str) and ref.lstrip("-").isdigit()):
            i = int(ref)
            if not -len(vs) <= i < len(vs):
                raise ConfigError(
                    f"version index {i} out of range for team {team!r}: "
                    f"{len(vs)} versions (use 0..{len(vs) - 1} or -1)"
                )
            return self.player(vs[i])
        for v in vs:
            if v.id == ref:
                return self.player(v)
        raise ConfigError(
            f"unknown version {ref!r} of team {team!r}; versions: "
            + ", ".join(nearest(str(ref), [v.id for v in vs])[:6])
            + ", ..."
        )

    def policy(self, p: Player) -> Opponent:
        pol = self.archive.policy(p.version)
        self._check_spaces(p, pol)
        return pol

    def _check_spaces(self, p: Player, pol: Any) -> None:
        """A version must fit the spaces of its team's agents in the run's env (a config.yaml
        edited after training would not)."""
        if self._spaces is None:
            env = self.env.make_env()
            try:
                self._spaces = {
                    t: (env.observation_space(ags[0]), env.action_space(ags[0]))
                    for t, ags in self.env.teams.items()
                }
            finally:
                env.close()
        obs_space, act_space = self._spaces[p.team]
        if not isinstance(pol, FrozenPolicy):
            return
        want_obs = tuple(getattr(obs_space, "shape", None) or ())
        n = getattr(act_space, "n", None)
        want_act = (
            f"{int(n)} discrete actions"
            if n is not None
            else f"actions of shape {tuple(getattr(act_space, 'shape', None) or ())}"
        )
        got_act = (
            f"{pol.n_actions} discrete actions"
            if pol.dist == "categorical"
            else f"actions of shape {pol.action_shape}"
        )
        got_obs = pol.obs_shape
        if got_obs != want_obs or got_act != want_act:
            raise ArchiveError(
                f"version {p.version} was trained for observations of shape {got_obs} and "
                f"{got_act}, but team {p.team!r} of the env in "
                f"{self.dir / 'config.yaml'} has {want_obs} and {want_act}: the config no "
                f"longer matches the archive; restore the config.yaml the run was trained with"
            )

    def owns(self, p: Player) -> bool:
        return p.run == str(self.dir)


# --- the matches table --------------------------------------------------------------------
def _load_results(text: str) -> list[EpisodeOutcome]:
    return [
        EpisodeOutcome(d["winner"], int(d["length"]), dict(d.get("returns") or {}))
        for d in json.loads(text)
    ]


def stored_results(store: RunStore, key: str) -> list[EpisodeOutcome]:
    row = store.conn.execute("SELECT results FROM matches WHERE key = ?", (key,)).fetchone()
    return _load_results(row["results"]) if row else []


def save_results(
    store: RunStore,
    env_fingerprint: str,
    rows: Sequence[tuple[str, MatchSpec, Sequence[EpisodeOutcome]]],
) -> None:
    """Insert or extend match rows ``(key, spec, all outcomes)``, in one transaction."""
    now = utc_now()
    with store.transaction() as conn:
        for key, spec, outcomes in rows:
            players = {
                p.team: {
                    "version": p.version,
                    "sha256": p.sha256,
                    "run": p.run,
                    "round": p.round,
                    "idx": p.idx,
                    "population": p.population,
                }
                for p in spec.players
            }
            row = conn.execute("SELECT created_at FROM matches WHERE key = ?", (key,)).fetchone()
            conn.execute(
                "INSERT OR REPLACE INTO matches(key, players, env, seed, deterministic, episodes,"
                " results, created_at, updated_at) VALUES (?,?,?,?,?,?,?,?,?)",
                (
                    key,
                    json.dumps(players, sort_keys=True),
                    env_fingerprint,
                    spec.seed,
                    int(spec.deterministic),
                    len(outcomes),
                    json.dumps([o.as_dict() for o in outcomes]),
                    row["created_at"] if row else now,
                    now,
                ),
            )


@dataclass
class StoredMatch:
    """A row of the ``matches`` table."""

    players: dict[str, dict[str, Any]]
    env: str
    seed: int
    deterministic: bool
    outcomes: list[EpisodeOutcome]
    created_at: str


def all_matches(store: RunStore) -> list[StoredMatch]:
    """Every stored match of a run, oldest first."""
    rows = store.conn.execute("SELECT * FROM matches ORDER BY created_at, key")
    return [
        StoredMatch(
            json.loads(r["players"]),
            r["env"],
            r["seed"],
            bool(r["deterministic"]),
            _load_results(r["results"]),
            r["created_at"],
        )
        for r in rows
    ]


# --- faults of a worker ----------------------------------------------------------------------
@dataclass(frozen=True)
class TaskFault:
    """An exception raised on a worker, as plain data; :meth:`error` raises it again here.

    A spwrap error keeps its class and one-line message, an OS error its errno and file (a
    full disk stays a full disk); anything else becomes a :class:`RunStateError` that names
    it, with the worker's traceback as its cause.
    """

    kind: str
    message: str
    errno: int | None = None
    filename: str | None = None
    traceback: str = ""

    @classmethod
    def of(cls, exc: BaseException) -> TaskFault:
        if isinstance(exc, SpwrapError):
            return cls(type(exc).__name__, str(exc))
        if isinstance(exc, OSError):
            return cls(
                "OSError",
                exc.strerror or str(exc),
                exc.errno,
                None if exc.filename is None else str(exc.filename),
            )
        first = str(exc).splitlines()[0] if str(exc) else ""
        return cls(type(exc).__name__, first, traceback=traceback.format_exc())

    def error(self, where: str = "on a worker") -> BaseException:
        cls = getattr(_errors, self.kind, None)
        if isinstance(cls, type) and issubclass(cls, SpwrapError):
            return cls(self.message)
        if self.kind == "OSError":
            return OSError(self.errno, self.message, self.filename)
        exc = RunStateError(f"{self.kind}: {self.message} ({where})".replace(":  (", " ("))
        exc.__cause__ = RuntimeError(self.traceback) if self.traceback else None
        return exc


class Workers:
    """The executor of ``executor=local|ray`` (options of a command that plays matches),
    started only when there is an episode to play: a tournament read from the cache starts
    no worker. A context manager; :meth:`close` stops what it started."""

    def __init__(
        self,
        name: str,
        max_parallel: int | None = None,
        address: str | None = None,
        num_cpus_per_task: float = 1.0,
    ) -> None:
        self.name = name
        self.max_parallel = max_parallel
        self.address = address
        self.num_cpus_per_task = num_cpus_per_task
        self._executor: Any = None

    @classmethod
    def of(cls, opts: Any) -> Workers | None:
        """The workers ``opts`` asks for (``executor=``, ``max_parallel=``, ``ray.*``), or
        ``None`` for this process."""
        name = getattr(opts, "executor", None)
        if name is None:
            return None
        ray = getattr(opts, "ray", None)
        return cls(
            name,
            getattr(opts, "max_parallel", None),
            getattr(ray, "address", None),
            float(getattr(ray, "num_cpus_per_task", 1.0)),
        )

    @property
    def executor(self) -> Any:
        if self._executor is None:
            from spwrap.executors import make_executor

            self._executor = make_executor(
                self.name, self.max_parallel, self.address, self.num_cpus_per_task
            )
        return self._executor

    def close(self) -> None:
        if self._executor is not None:
            self._executor.close()
            self._executor = None

    def __enter__(self) -> Workers:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


_WORKERS: ContextVar[Any] = ContextVar("spwrap_match_workers", default=None)


@contextmanager
def playing_on(workers: Any) -> Iterator[None]:
    """Every :class:`MatchRunner` made inside (without ``workers=``) plays on ``workers``
    (``None``: in this process); the commands wrap their work in it, so the tournament and
    crosstest engines need no executor argument."""
    token = _WORKERS.set(workers)
    try:
        yield
    finally:
        _WORKERS.reset(token)


# --- the batched runner --------------------------------------------------------------------
def play_episodes(
    env: EnvContext,
    specs: Sequence[MatchSpec],
    episodes: Sequence[tuple[int, int]],
    policy: Callable[[Player], Opponent],
    n_envs: int,
    on_episode: Callable[[int], None] | None = None,
) -> tuple[dict[int, dict[int, EpisodeOutcome]], int]:
    """Play ``episodes`` (``(spec index, episode index)``, episode ``k`` reset with
    ``seed + k``) of ``specs`` in ``n_envs`` batched env copies; return spec index ->
    episode index -> outcome, and the env steps taken. Nothing is stored."""
    queue = deque(episodes)
    new: dict[int, dict[int, EpisodeOutcome]] = {}
    check = env.check_finite
    copies: list[EnvCopy] = []
    try:
        for c in range(min(n_envs, len(queue))):
            copies.append(
                EnvCopy(
                    env.make_env(),
                    env.teams,
                    learner="",
                    outcome=env.outcome,
                    where=f"copy {c}",
                    check_finite=check,
                )
            )
    except BaseException:
        for m in copies:
            m.env.close()
        raise
    slots: list[tuple[int, int] | None] = [None] * len(copies)

    def in_match(c: int, exc: EnvError) -> EnvError:
        """``exc`` with the match copy ``c`` was playing: its versions and episode."""
        sl = slots[c]
        if sl is None:
            return exc
        s = specs[sl[0]]
        several = len({p.run for p in s.players}) > 1
        names = " vs ".join(
            f"{p.team} {Path(p.run).name + '/' if several else ''}{p.version}" for p in s.players
        )
        return EnvError(f"{exc}, in the match {names}, episode {sl[1]} (seed {s.seed + sl[1]})")

    def start(c: int) -> None:
        if not queue:
            slots[c] = None
            return
        i, k = queue.popleft()
        s = specs[i]
        m = copies[c]
        m.set_opponents(
            FixedOpponents(
                {p.team: policy(p) for p in s.players}, {p.team: p.version for p in s.players}
            )
        )
        slots[c] = (i, k)
        try:
            m.reset(seed=s.seed + k)
        except EnvError as exc:
            raise in_match(c, exc) from exc

    done = steps = 0
    try:
        for c in range(len(copies)):
            start(c)
        while any(sl is not None for sl in slots):
            groups: dict[tuple[int, bool], tuple[Opponent, list[tuple[int, str]]]] = {}
            for c, m in enumerate(copies):
                sl = slots[c]
                if sl is None:
                    continue
                det = specs[sl[0]].deterministic
                for _, agent, opp in m.opponent_agents():
                    groups.setdefault((id(opp), det), (opp, []))[1].append((c, agent))
            actions: list[dict[str, Any]] = [{} for _ in copies]
            for (_, det), (opp, members) in groups.items():
                obs = np.stack([copies[c].obs[a] for c, a in members])
                if check and not all_finite(obs):
                    for (c, a), row in zip(members, obs):
                        if not all_finite(row):
                            raise in_match(
                                c,
                                EnvError(
                                    f"observation of {a} is {nonfinite_kind(row)} {copies[c].at()}"
                                ),
                            )
                acts = opp.act(obs, deterministic=det)
                for (c, a), act in zip(members, acts):
                    actions[c][a] = act
            for c, m in enumerate(copies):
                sl = slots[c]
                if sl is None:
                    continue
                try:
                    out = m.step(actions[c])
                except EnvError as exc:
                    raise in_match(c, exc) from exc
                steps += 1
                if out.done:
                    assert out.result is not None
                    new.setdefault(sl[0], {})[sl[1]] = EpisodeOutcome(
                        out.winner, out.result.length, out.result.team_returns()
                    )
                    done += 1
                    if on_episode is not None:
                        on_episode(done)
                    start(c)
    finally:
        for m in copies:
            m.env.close()
    return new, steps


@dataclass(frozen=True)
class MatchShare:
    """One worker's share of the episodes of a :meth:`MatchRunner.play` (plain data)."""

    env_dir: str
    fingerprint: str
    run_dirs: tuple[str, ...]
    specs: tuple[MatchSpec, ...]
    episodes: tuple[tuple[int, int], ...]
    n_envs: int


def play_share(share: MatchShare) -> tuple[dict[tuple[int, int], EpisodeOutcome], int] | TaskFault:
    """On a worker: open the runs read-only, play the share, return its outcomes by
    ``(spec index, episode index)`` and the env steps; store nothing."""
    try:
        with ExitStack() as stack:
            runs = {d: stack.enter_context(EvalRun(d)) for d in share.run_dirs}
            env = runs[share.env_dir].env
            if env.fingerprint != share.fingerprint:
                raise RunStateError(
                    f"{share.env_dir}/config.yaml changed while the matches "
                    f"were played; run the command again"
                )
            policies: dict[tuple[str, str], Opponent] = {}

            def policy(p: Player) -> Opponent:
                pol = policies.get((p.run, p.version))
                if pol is None:
                    pol = policies[(p.run, p.version)] = runs[p.run].policy(p)
                return pol

            new, steps = play_episodes(env, share.specs, share.episodes, policy, share.n_envs)
        return {(i, k): o for i, eps in new.items() for k, o in eps.items()}, steps
    except Exception as exc:
        return TaskFault.of(exc)


class MatchRunner:
    """Plays matches in one batched set of env copies.

    Args:
        env: the env every match is played on.
        n_envs: env copies stepped together (at most one per pending episode).
        workers: play the episodes on these workers (:class:`Workers` or an executor of
            :mod:`spwrap.executors`) instead of in this process; results and cache rows are
            the same. Default: those of the enclosing :func:`playing_on`, else none.

    A fault of the env (an exception, the old gym API, a wrong shape, with
    ``env.check_finite`` a NaN or inf) is an :class:`~spwrap.errors.EnvError` of one line that
    names the copy, the step, the match's versions and the episode; nothing of the matches in
    play is stored.
    """

    def __init__(self, env: EnvContext, n_envs: int = 64, workers: Any = None) -> None:
        if n_envs < 1:
            raise ConfigError(f"n_envs={n_envs}: must be at least 1")
        self.env = env
        self.n_envs = n_envs
        self.workers = workers if workers is not None else _WORKERS.get()
        self.env_steps = 0
        self.episodes_played = 0
        #: ``(run dir, key, spec, outcomes)`` of the rows ``play(save=False)`` did not store
        self.unsaved: list[tuple[str, str, MatchSpec, list[EpisodeOutcome]]] = []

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
        fp = self.env.fingerprint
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
            best: list[EpisodeOutcome] = []
            for run_dir in dict.fromkeys(p.run for p in s.players):
                got = stored_results(by_dir[run_dir].store, key)
                if len(got) > len(best):
                    best = got
            have.append(best)
        queue = [(i, k) for i, s in enumerate(specs) for k in range(len(have[i]), s.episodes)]
        env_dir = next((d for d, r in by_dir.items() if r.env is self.env), None) or next(
            (d for d, r in by_dir.items() if r.env.fingerprint == fp), None
        )
        if queue and self.workers is not None and env_dir is not None:
            new = self._play_on_workers(specs, queue, by_dir, env_dir, on_episode)
        else:
            policies: dict[tuple[str, str], Opponent] = {}

            def policy(p: Player) -> Opponent:
                pol = policies.get((p.run, p.version))
                if pol is None:
                    pol = policies[(p.run, p.version)] = by_dir[p.run].policy(p)
                return pol

            new, steps = play_episodes(self.env, specs, queue, policy, self.n_envs, on_episode)
            self.env_steps += steps
        self.episodes_played += sum(len(eps) for eps in new.values())
        stored: dict[str, tuple[list[EpisodeOutcome], int]] = {}
        writes: dict[str, list[tuple[str, MatchSpec, list[EpisodeOutcome]]]] = {}
        for i, (s, key) in enumerate(zip(specs, keys)):
            extra = new.get(i, {})
            outcomes = have[i] + [extra[k] for k in sorted(extra)]
            if extra:
                for run_dir in dict.fromkeys(p.run for p in s.players):
                    writes.setdefault(run_dir, []).append((key, s, outcomes))
            stored[key] = (outcomes, len(extra))
        for run_dir, rows in writes.items():
            if save:
                save_results(by_dir[run_dir].store, fp, rows)
            else:
                self.unsaved.extend((run_dir, *row) for row in rows)
        results, counted = [], set()
        for s, key in zip(all_specs, all_keys):
            outcomes, played = stored[key]
            results.append(
                MatchResult(s, outcomes[: s.episodes], played=0 if key in counted else played)
            )
            counted.add(key)
        return results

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
                )
            )
            maps.append(local)
        new: dict[int, dict[int, EpisodeOutcome]] = {}
        done = 0
        from spwrap.executors import TaskFailed

        with closing(ex.map(play_share, shares)) as results:  # a failure stops the others
            for j, res in results:
                if isinstance(res, TaskFault):
                    raise res.error("on a match worker")
                if isinstance(res, TaskFailed):
                    raise RunStateError(
                        f"a match worker failed: {res.message.rstrip('.')}; "
                        f"run the command again (nothing of these matches "
                        f"was stored)"
                    )
                outcomes, steps = res
                for (li, k), o in outcomes.items():
                    new.setdefault(maps[j][li], {})[k] = o
                self.env_steps += steps
                done += len(outcomes)
                if on_episode is not None:
                    on_episode(done)
        return new


def check_same_env(runs: Sequence[EvalRun]) -> EnvContext:
    """The one env all ``runs`` were trained on (crosstests need one)."""
    first = runs[0]
    for r in runs[1:]:
        if r.env.fingerprint != first.env.fingerprint:
            raise ConfigError(
                f"runs were trained on different envs: {first.dir} has "
                f"{first.env.pack.name} {first.env.params.model_dump(mode='json')} and teams "
                f"{first.env.teams}, {r.dir} has {r.env.pack.name} "
                f"{r.env.params.model_dump(mode='json')} and teams {r.env.teams}"
            )
    return first.env


@dataclass(frozen=True)
class Scorer:
    """The normalised performance P in [0, 1] of a team in a match.

    ``metric="win"``: the win rate, draws counted as half a win. ``metric="length"``: the mean
    episode length over the step limit for ``long_team`` (the team that wants long episodes,
    the prey), one minus that for every other team (the thesis' "max_steps - length").
    """

    metric: str = "win"
    long_team: str | None = None
    max_length: int | None = None

    def __call__(self, result: MatchResult, team: str) -> float:
        if self.metric == "win":
            return result.score(team)
        assert self.max_length
        frac = min(1.0, result.mean_length() / self.max_length)
        return frac if team == self.long_team else 1.0 - frac


def make_scorer(env: EnvContext, metric: str, long_team: str | None = None) -> Scorer:
    if metric == "win":
        return Scorer("win")
    if metric != "length":
        raise ConfigError(f"metric={metric!r}; accepted: win, length")
    team = long_team or ("prey" if "prey" in env.teams else None)
    if team is None or team not in env.teams:
        raise ConfigError(
            f"metric=length needs long_team=TEAM (the team that wants long "
            f"episodes); got {long_team!r}, teams: {', '.join(env.teams)}"
        )
    max_len = env.max_length()
    if max_len is None:
        raise ConfigError(
            f"metric=length needs the env's step limit, but the parameters of "
            f"env {env.pack.name!r} name none (max_cycles, max_steps); "
            f"use metric=win"
        )
    return Scorer("length", team, max_len)
