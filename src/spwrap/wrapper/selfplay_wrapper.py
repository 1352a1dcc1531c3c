"""SelfPlayWrapper: self-play for your own PettingZoo env in your own SB3 training loop.

The wrapper gives each team an SB3 VecEnv whose opponents come from the run's archive through
a sampler, freezes your models into that archive, and keeps an ordinary run directory: the
same ``run.db`` (versions, episodes, picks), ``config.yaml``, ``archive/`` and
``metrics.csv`` that ``spwrap run`` writes, so ``spwrap tournament``, ``gauntlet``,
``crosstest``, ``report`` and ``play`` work on it. The env is recorded by module and function
(:mod:`spwrap.env.envref`), as the ``pettingzoo`` env pack names one.

Example (README "As a library" has the whole loop):
    >>> sp = SelfPlayWrapper(env_fn, {"predator": "adversary_*", "prey": "agent_*"},
    ...                      sampler="pfsp", run_dir="runs/mine")  # doctest: +SKIP
    >>> model = PPO("MlpPolicy", sp.vec_env("predator"))  # doctest: +SKIP
    >>> model.learn(30_000, callback=sp.callback("predator", save_every=10_000))  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any, cast

import numpy as np

from spwrap.config.schema import MAX_COUNT, MAX_SEED, ResolvedConfig, resolve
from spwrap.config.tree import normalize
from spwrap.env import envref
from spwrap.env.copies import make_pack_env, team_space
from spwrap.env.teams import TeamSpec
from spwrap.errors import ConfigError, RunStateError, TeamSpecError, cut, nearest
from spwrap.evaluation.ratings.elo import OnlineElo
from spwrap.plugins.registry import Registry, get_registry
from spwrap.plugins.sampler import SamplerParams
from spwrap.policies.freeze import freeze_model
from spwrap.policies.outcomes import ENSEMBLE_SEP, count_outcome, summarize, win_stats
from spwrap.policies.pool import ArchivePool, Evaluator, PickContext
from spwrap.storage.archive import Archive
from spwrap.storage.lock import RunLock
from spwrap.storage.store import EpisodeRow, RunStore
from spwrap.storage.wrapper_run import (
    ELO_KEY,
    POOLS_KEY,
    check_identity,
    create_store,
    load_wrapper_config,
    write_metrics,
)
from spwrap.training.memory import check_env_copies
from spwrap.trust import new_run_folder
from spwrap.wrapper.callback import SelfPlayCallback
from spwrap.wrapper.models import model_record
from spwrap.wrapper.vec_env import TurnHooks, WrapperVecEnv


@dataclass
class _Team:
    """What the wrapper keeps for one team: its VecEnv and the episodes not yet stored."""

    venv: WrapperVecEnv
    pool: ArchivePool
    pending: list[dict[str, Any]] = field(default_factory=list)
    since_version: list[dict[str, Any]] = field(default_factory=list)
    base_timesteps: int = 0


class SelfPlayWrapper:
    """Self-play over a PettingZoo ParallelEnv for a training loop of your own.

    Args:
        env_fn: any callable that returns a new ``ParallelEnv`` (a lambda, a function,
            ``functools.partial``, a class); it makes every env of this wrapper. The run
            records its name when it has one another process can import (a module-level
            function, see :mod:`spwrap.env.envref`); else ``env.unnamed`` says why, with an
            :class:`~spwrap.env.envref.UnnamedEnvWarning`.
        teams: team -> agent ids or glob patterns (``{"prey": "agent_*"}``); the order is
            the order the teams take turns in.
        sampler: the opponent sampler's name (``spwrap plugins`` lists them).
        sampler_params: its parameters (``{"weighting": "hard"}`` for ``pfsp``).
        run_dir: the run directory to create (it must not hold a run).
        n_envs: env copies per team.
        switch: ``"episode"`` (each copy picks opponents at its resets) or ``"rollout"``
            (at each rollout start; needs :meth:`callback` in ``learn``).
        seed: seeds the samplers and the env copies.
        deterministic_opponents: opponents act deterministically instead of sampling.
        registry: the plugins (the process-wide registry by default).

    Raises:
        ConfigError: ``env_fn`` is not callable, or a setting is invalid.
        RunStateError: ``run_dir`` already holds a run.
    """

    def __init__(
        self,
        env_fn: Callable[..., Any],
        teams: Mapping[str, str | Sequence[str]],
        sampler: str = "uniform",
        sampler_params: Mapping[str, Any] | None = None,
        run_dir: str | Path = "runs/selfplay",
        n_envs: int = 8,
        switch: str = "episode",
        seed: int = 0,
        deterministic_opponents: bool = False,
        registry: Registry | None = None,
    ) -> None:
        _check_arguments(
            teams, sampler, sampler_params, run_dir, n_envs, switch, seed, deterministic_opponents
        )
        tree = {
            "env": envref.record(env_fn).config(),
            "teams": {t: {"agents": _patterns(t, p)} for t, p in teams.items()},
            "team_order": list(teams),
            "sampler": {"name": sampler, **dict(sampler_params or {})},
            "n_envs": n_envs,
            "switch": switch,
            "seed": seed,
            "deterministic_opponents": deterministic_opponents,
            "run_dir": str(run_dir),
        }
        if registry is not None and not isinstance(registry, Registry):
            raise ConfigError(
                f"SelfPlayWrapper: registry must be a spwrap Registry (build_registry()) or "
                f"None, got {cut(registry)}"
            )
        cfg = resolve(normalize(tree), registry or get_registry())
        check_env_copies(len(teams) * cfg.raw.n_envs)  # every team's VecEnv, before any is built
        self._setup(envref.with_factory(cfg, env_fn))
        self._create()

    @classmethod
    def open(
        cls,
        run_dir: str | Path,
        registry: Registry | None = None,
        env_fn: Callable[..., Any] | None = None,
    ) -> SelfPlayWrapper:
        """Reopen a run a wrapper made, to train it further: the archive, the samplers'
        state and the episode log continue where they were.

        Args:
            run_dir: the run directory.
            registry: the plugins (the process-wide registry by default).
            env_fn: the env factory (needed when the run recorded none, ``env.unnamed`` in
                its ``config.yaml``; else its recorded ``env.module`` is used).

        Raises:
            RunStateError: ``run_dir`` is not a run, is in use, or was made by ``spwrap run``
                (continue those with ``spwrap resume``).
        """
        if not isinstance(run_dir, str | Path) or not str(run_dir):
            raise ConfigError(
                f"SelfPlayWrapper.open: run_dir must be a path (str or Path), got {cut(run_dir)}"
            )
        run_dir = Path(run_dir)
        self = cls.__new__(cls)
        cfg = load_wrapper_config(run_dir, registry or get_registry())
        self._setup(envref.with_factory(cfg, env_fn))
        self.lock.acquire()
        envref.supply(run_dir, getattr(self.cfg.env.item, "env_fn", None))  # for what it opens
        try:
            self.store = RunStore(run_dir / "run.db")
            self.store.check_values()  # an edited run.db is refused before it is used
            check_identity(self.store, self.cfg)
            self.archive = Archive(run_dir, self.store, cache_size=self.cfg.raw.opponent_cache)
            self.archive.verify()  # every version, before the run relies on one
            self.archive.discard_orphans()  # files of a version a killed wrapper never added
            self._load_elo()
            write_metrics(self.store, self.run_dir, self.team_order)
        except BaseException:
            self.close()
            raise
        return self

    # --- setup --------------------------------------------------------------------------
    def _setup(self, cfg: ResolvedConfig) -> None:
        self.cfg = cfg
        self.run_dir = Path(cfg.run_dir)
        self.lock = RunLock(self.run_dir)
        self._teams: dict[str, _Team] = {}
        self._round: dict[str, int] = {}  # team -> the round of its current turn
        self._last: str | None = None  # the team that stepped last
        self.online_elo = OnlineElo(k=cfg.raw.elo_k)  # the trainer's, learner "<team>-p0"
        spec = TeamSpec({t: tc.agents for t, tc in cfg.raw.teams.items() if tc.agents})
        env = self.make_env()
        try:
            self.teams = spec.resolve(env.possible_agents)
            self.spaces = {
                t: (team_space(env, a, "observation"), team_space(env, a, "action"))
                for t, a in self.teams.items()
            }
        finally:
            env.close()
        self.team_order = list(cfg.raw.team_order or self.teams)
        self.sampler_params = cast(SamplerParams, cfg.sampler.params)
        if self.sampler_params.scripted:
            raise ConfigError(
                "sampler.scripted: the env of a SelfPlayWrapper has no scripted bots; "
                "leave sampler.scripted empty"
            )

    def _create(self) -> None:
        d = self.run_dir
        new_run_folder(
            d, f"reopen it with SelfPlayWrapper.open({str(d)!r}) or choose another run_dir"
        )
        self.lock.acquire()
        envref.supply(d, getattr(self.cfg.env.item, "env_fn", None))  # for what it opens
        try:
            self.store = create_store(self.cfg)
            self.archive = Archive(d, self.store, cache_size=self.cfg.raw.opponent_cache)
        except BaseException:
            self.close()
            raise

    def make_env(self, render_mode: str | None = None) -> Any:
        """A new env, made by the wrapper's ``env_fn``."""
        return make_pack_env(self.cfg.env.item, self.cfg.env.params, render_mode)

    def _check_team(self, team: str) -> str:
        if not isinstance(team, str) or team not in self.teams:
            if not isinstance(team, str):
                raise TeamSpecError(
                    f"team must be a team name (str), got {cut(team)}; teams: "
                    + ", ".join(self.teams)
                )
            raise TeamSpecError(
                f"unknown team {team!r}; teams: " + ", ".join(nearest(team, self.teams))
            )
        return team

    def _check_open(self) -> None:
        if not self.lock.held:
            raise RunStateError(f"the SelfPlayWrapper of {self.run_dir} is closed")

    # --- the VecEnvs --------------------------------------------------------------------
    def vec_env(self, team: str) -> WrapperVecEnv:
        """The SB3 VecEnv that trains ``team`` (the same one at every call): ``n_envs``
        copies x the team's agents as slots, every other team played by versions the
        sampler picks from the archive, picks and episodes logged in the run."""
        self._check_open()
        self._check_team(team)
        if team in self._teams:
            return self._teams[team].venv
        raw, seed = self.cfg.raw, self.cfg.raw.seed
        ti = self.team_order.index(team)
        opp = [t for t in self.team_order if t != team]
        samplers = {t: self.cfg.sampler.item.make(self.sampler_params) for t in opp}
        rngs = {t: np.random.default_rng([seed, ti, 0, self.team_order.index(t)]) for t in opp}
        pool = ArchivePool(
            self.archive,
            samplers,
            rngs,
            learner_team=team,
            population=0,
            evaluator=self._online_tournament(team),
        )
        saved = (self.store.meta(POOLS_KEY) or {}).get(team)
        if saved:
            pool.load_state_dict(saved)
        pool.win_stats = win_stats(self.store.episode_opponents(team, 0), team)
        hooks = TurnHooks(
            partial(self._before_reset, team),
            partial(self._turn, team),
            partial(self._record, team),
        )
        venv = WrapperVecEnv(
            hooks,
            [self.make_env] * raw.n_envs,
            self.teams,
            team,
            pool,
            outcome=self.cfg.env.item.outcome,
            switch=raw.switch,
            deterministic_opponents=raw.deterministic_opponents,
            check_finite=raw.check_finite,
        )
        venv.seed((seed * 100_003 + ti) % 2**32)
        done = [r["timesteps"] for r in self.store.episodes(team)]
        self._teams[team] = _Team(venv, pool, base_timesteps=max(done, default=0))
        self._set_context(team)
        return venv

    def _online_tournament(self, team: str) -> Evaluator:
        """The online tournament of samplers that run one (``competitive``) for ``team``'s
        opponents: the trainer's, its matches stored in the run's evaluation cache at once."""
        from spwrap.evaluation.engine import save_results
        from spwrap.training.phase import PhaseEvaluator

        seed = self.cfg.raw.seed
        tournament = PhaseEvaluator(self.run_dir, self.archive, team, 0, self.team_order, seed)

        def evaluate(opp_team: str, version_ids: list[str], episodes: int) -> dict[str, float]:
            if self.archive.latest(team) is None:
                raise RunStateError(
                    f"sampler {self.cfg.sampler.name!r} plays {team!r}'s newest version "
                    f"against {opp_team!r}'s: add one with sp.add_version({team!r}, model) "
                    f"before training {team!r}"
                )
            self.flush()  # the matches open the run as a reader: it sees what is stored
            scores = tournament(opp_team, version_ids, episodes)
            if tournament.rows:
                save_results(self.store, tournament.env, [r[1:] for r in tournament.rows])
                tournament.rows = []
            return scores

        return evaluate

    def next_round(self, team: str) -> int:
        """The round of ``team``'s next turn: its newest version's round + 1 (0 at first)."""
        latest = self.archive.latest(team)
        return 0 if latest is None else max(latest.round, -1) + 1

    def current_round(self, team: str) -> int:
        """The round of ``team``'s current turn (of its next, before it steps)."""
        return self._round.get(self._check_team(team), self.next_round(team))

    def _set_context(self, team: str) -> None:
        latest = self.archive.latest(team)
        rnd = self._round.get(team, self.next_round(team))
        self._teams[team].pool.context = PickContext(rnd, team, 0, latest.id if latest else "")

    def _before_reset(self, team: str) -> None:
        """A team's VecEnv resets: every opponent team needs a version to play."""
        missing = [t for t in self.team_order if t != team and not self.archive.versions(t)]
        if missing:
            t = missing[0]
            raise RunStateError(
                f"team {t!r} has no version in the archive to play against {team!r}: add "
                f"one with sp.add_version({t!r}, model) before training {team!r}"
            )
        self._turn(team)

    def _turn(self, team: str) -> None:
        """``team`` steps: when another team stepped last, its turn (a round) begins: what
        is pending is stored, the round is the team's newest version's + 1, and the samplers
        of its opponents refresh (``Sampler.prepare``)."""
        if self._last == team:
            return
        self.flush()
        self._round[team] = self.next_round(team)
        self._set_context(team)
        self._teams[team].pool.prepare(self._round[team])
        self._last = team  # only now: a turn whose samplers failed to prepare starts again

    # --- the logs -----------------------------------------------------------------------
    def _record(self, team: str, outcome: dict[str, Any], transitions: int) -> None:
        t = self._teams[team]
        row = {**outcome, "timesteps": t.base_timesteps + transitions}
        t.pending.append(row)
        t.since_version.append(row)

    def flush(self, team: str | None = None) -> None:
        """Store the finished episodes and the picks not yet stored (of one team or all),
        with the samplers' state; win statistics (``pfsp``) count them from now on."""
        self._check_open()
        if team is not None:
            self._check_team(team)
        for name in [team] if team is not None else list(self._teams):
            t = self._teams.get(name)
            if t is None or not (t.pending or t.pool.picks):
                continue  # nothing new: the samplers' state changes only with a pick
            pool = t.pool
            rnd, _, _, learner = pool.context
            rows = [
                EpisodeRow(
                    rnd,
                    name,
                    0,
                    learner,
                    o["opponents"],
                    o["winner"],
                    o["length"],
                    o["returns"],
                    o["timesteps"],
                )
                for o in t.pending
            ]
            picks = pool.take_picks()
            states = dict(self.store.meta(POOLS_KEY) or {})
            states[name] = pool.state_dict()
            for o in t.pending:  # the online Elo, episode by episode, as the trainer's ledger
                self.online_elo.record_outcome(
                    f"{name}-p0", name, o["opponents"], o["winner"], sep=ENSEMBLE_SEP
                )
            with self.store.transaction() as conn:
                self.store.add_episodes(rows, conn)
                self.store.add_picks(picks, conn)
                self.store.set_meta(POOLS_KEY, states, conn)
                self.store.set_meta(ELO_KEY, self.online_elo.state_dict(), conn)
            for o in t.pending:
                count_outcome(pool.win_stats, o["opponents"], o["winner"] == name)
            t.pending = []

    # --- versions -----------------------------------------------------------------------
    def add_version(self, team: str, model: Any, round: int | None = None) -> str:
        """Freeze ``model``'s policy into the archive as a new version of ``team``.

        Args:
            team: the team the model plays.
            model: an SB3 model with an MLP policy (PPO, A2C, SAC, TD3, DDPG; sb3-contrib's
                TRPO and TQC), hashed and stored pickle-free.
            round: the version's round; by default -1 for an untrained model, else the
                team's last round + 1.

        Returns:
            The version id (``"<team>-p0-v0003"``).

        Raises:
            FreezeError: the model's policy cannot be exported (a CNN, a custom network).
        """
        self._check_open()
        self._check_team(team)
        if round is not None:
            round = _count("round", round, lo=-1, where=f"add_version({team!r})")
        if not hasattr(model, "policy") or not hasattr(model, "observation_space"):
            raise ConfigError(
                f"add_version({team!r}): model must be an SB3 model (PPO, SAC, ...) trained "
                f"on sp.vec_env({team!r}), got {cut(model)}"
            )
        tensors, arch = freeze_model(model)
        obs_space, act_space = self.spaces[team]
        if model.observation_space.shape != obs_space.shape or model.action_space != act_space:
            raise ConfigError(
                f"add_version({team!r}): the model observes {model.observation_space} and "
                f"acts in {model.action_space}, but team {team!r} observes {obs_space} and "
                f"acts in {act_space}: give the model trained on sp.vec_env({team!r})"
            )
        trained = int(getattr(model, "num_timesteps", 0))
        if round is None:
            round = -1 if trained == 0 else self._round.get(team, self.next_round(team))
        if team in self._teams:
            self.flush(team)
        outcomes = self._teams[team].since_version if team in self._teams else []
        learner = f"{team}-p0"
        metrics = summarize(outcomes, team) | {
            "algo": arch.get("algo"),
            "elo": self.online_elo.rating(learner),  # the version starts from it
            "model": model_record(model),
        }
        info = self.archive.register(
            self.archive.write(team, 0, round, trained, tensors, arch, metrics)
        )
        self.online_elo.add_version(learner, info.id)
        self.store.set_meta(ELO_KEY, self.online_elo.state_dict())
        if round >= 0:
            write_metrics(self.store, self.run_dir, self.team_order)
        if team in self._teams:
            self._teams[team].since_version = []
        for t in self._teams:
            self._set_context(t)
        return info.id

    def elo(self, team: str) -> float:
        """The online Elo of ``team``'s learner now: the trainer's
        (:class:`~spwrap.evaluation.ratings.elo.OnlineElo`, ``k`` 16), updated after each
        stored episode against the version it played; each version starts from the rating
        its learner had when it was added (``metrics.csv``'s ``elo``)."""
        return self.online_elo.rating(f"{self._check_team(team)}-p0")

    def _load_elo(self) -> None:
        """The online Elo as last stored; a version added after that (a wrapper killed
        between the version and the rating) rates from its metrics' ``elo``."""
        self.online_elo.load_state_dict(self.store.meta(ELO_KEY) or {})
        for v in self.store.versions():
            start = v.metrics.get("elo")
            if v.id not in self.online_elo.versions and isinstance(start, int | float):
                self.online_elo.versions[v.id] = float(start)

    def versions(self, team: str) -> list[str]:
        """The version ids of ``team``, oldest first."""
        return [v.id for v in self.archive.versions(self._check_team(team))]

    def callback(self, team: str, save_every: int | None = None, verbose: int = 0) -> Any:
        """An SB3 callback for ``model.learn``: adds a version of ``team`` every
        ``save_every`` timesteps, switches opponents per rollout with ``switch="rollout"``,
        stores episodes and picks, and logs ``selfplay/win_rate``, ``selfplay/mean_ep_length``,
        ``selfplay/elo``, ... (the trainer's TensorBoard names) and the opponents' versions to
        the model's logger.

        Example:
            >>> model.learn(30_000, callback=sp.callback("prey", save_every=10_000))  # doctest: +SKIP
        """
        self._check_team(team)
        if save_every is not None:
            save_every = _count("save_every", save_every, lo=1, where=f"callback({team!r})")
        verbose = _count("verbose", verbose, lo=0, where=f"callback({team!r})")
        return SelfPlayCallback(self, team, save_every, verbose)

    # --- closing ------------------------------------------------------------------------
    def close(self) -> None:
        """Store what is pending, close the env copies and release the run."""
        if self.lock.held and getattr(self, "store", None) is not None:
            try:
                self.flush()
            finally:
                for t in self._teams.values():
                    t.venv.close()
                self.store.close()
        if self.lock.held:
            envref.withdraw(self.run_dir)
        self.lock.release()

    def __enter__(self) -> SelfPlayWrapper:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def _patterns(team: str, value: str | Sequence[str]) -> list[str]:
    items = (
        [value]
        if isinstance(value, str)
        else list(value)
        if isinstance(value, list | tuple)
        else []
    )
    if not items or not all(isinstance(p, str) and p for p in items):
        raise ConfigError(
            f"teams[{team!r}] needs agent ids or glob patterns, e.g. 'adversary_*'; "
            f"got {cut(value)}"
        )
    return items


def _count(name: str, value: Any, lo: int, where: str) -> int:
    """``value`` as an int in ``lo..MAX_COUNT`` (never a bool, a float or a string)."""
    if not isinstance(value, int | np.integer) or isinstance(value, bool | np.bool_):
        raise ConfigError(
            f"{where}: {name} must be an int, got {cut(value)} ({type(value).__name__})"
        )
    if not lo <= int(value) <= MAX_COUNT:
        raise ConfigError(f"{where}: {name}={cut(value)} is out of range ({lo} to {MAX_COUNT})")
    return int(value)


def _check_arguments(
    teams: Any,
    sampler: Any,
    sampler_params: Any,
    run_dir: Any,
    n_envs: Any,
    switch: Any,
    seed: Any,
    deterministic_opponents: Any,
) -> None:
    """The constructor's arguments, each of its type and range, before anything is made."""
    where = "SelfPlayWrapper"
    if not isinstance(teams, Mapping) or len(teams) < 2:
        raise ConfigError(
            f"{where}: teams must be a mapping of at least two teams to agent patterns, "
            f"e.g. {{'predator': 'adversary_*', 'prey': 'agent_*'}}; got {cut(teams)}"
        )
    for team in teams:
        if not isinstance(team, str) or not team or "." in team:
            raise ConfigError(
                f"{where}: team names must be non-empty strings without '.', got {cut(team)}"
            )
    if not isinstance(sampler, str) or not sampler:
        raise ConfigError(f"{where}: sampler must be a sampler's name (str), got {cut(sampler)}")
    if sampler_params is not None and not isinstance(sampler_params, Mapping):
        raise ConfigError(
            f"{where}: sampler_params must be a mapping of the sampler's parameters or None, "
            f"got {cut(sampler_params)}"
        )
    if not isinstance(run_dir, str | Path) or not str(run_dir):
        raise ConfigError(f"{where}: run_dir must be a path (str or Path), got {cut(run_dir)}")
    _count("n_envs", n_envs, lo=1, where=where)
    if not isinstance(switch, str):
        raise ConfigError(f"{where}: switch must be 'episode' or 'rollout', got {cut(switch)}")
    if not isinstance(seed, int | np.integer) or isinstance(seed, bool | np.bool_):
        raise ConfigError(f"{where}: seed must be an int, got {cut(seed)}")
    if not 0 <= int(seed) <= MAX_SEED:
        raise ConfigError(f"{where}: seed={seed} is out of range (0 to {MAX_SEED})")
    if not isinstance(deterministic_opponents, bool | np.bool_):
        raise ConfigError(
            f"{where}: deterministic_opponents must be True or False, "
            f"got {cut(deterministic_opponents)}"
        )
