"""One running episode of a ParallelEnv seen from a learner team: the shared core of
:class:`~spwrap.env.vec.selfplay.SelfPlayVecEnv` and the single-copy :class:`~spwrap.env.vec.gym_view.SelfPlayEnv`.

An env copy keeps the last observation of every agent, who is still alive, the returns so far,
and which opponent plays each opponent team. It does not choose opponent actions itself: its
owner batches them across copies and hands the full action dict to :meth:`EnvCopy.step`.
"""

from __future__ import annotations

import math
import traceback
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from pettingzoo import ParallelEnv

from spwrap.env.teams import EpisodeResult, OutcomeRule, TeamSpec, higher_return
from spwrap.env.wrappers import WrapperSpec, apply_wrappers
from spwrap.errors import EnvError, SpwrapError, TeamSpecError
from spwrap.params import PluginParams
from spwrap.plugins.envpack import EnvPack, Opponent


class OpponentSource(Protocol):
    """Hands out the opponent that plays a team for the next episode (or rollout): what a
    self-play VecEnv draws its opponents from. :class:`FixedOpponents` always hands out the
    same ones; a learner's opponent pool (:class:`~spwrap.policies.pool.ArchivePool`) draws versions
    from the archive with its samplers."""

    def pick(self, team: str) -> tuple[str, Opponent]:
        """Return ``(label, opponent)``: a version id (or bot name) and what acts for it."""
        ...


class FixedOpponents:
    """An opponent pool that always returns the same opponent for each team.

    Example:
        >>> pool = FixedOpponents({"prey": RandomOpponent(space)})  # doctest: +SKIP
    """

    def __init__(self, opponents: dict[str, Opponent], labels: dict[str, str] | None = None):
        self.opponents = dict(opponents)
        self.labels = dict(labels or {})

    def pick(self, team: str) -> tuple[str, Opponent]:
        try:
            opp = self.opponents[team]
        except KeyError:
            raise TeamSpecError(
                f"no opponent given for team {team!r}; given: {sorted(self.opponents)}"
            ) from None
        return self.labels.get(team, type(opp).__name__), opp


def resolve_teams(env: ParallelEnv, teams: TeamSpec | dict[str, list[str]]) -> dict[str, list[str]]:
    """Team -> agent ids of ``env`` (a TeamSpec is resolved against ``possible_agents``)."""
    if isinstance(teams, TeamSpec):
        return teams.resolve(env.possible_agents)
    return TeamSpec({t: list(a) for t, a in teams.items()}).resolve(env.possible_agents)


def team_space(env: ParallelEnv, agents: list[str], kind: str) -> gym.Space:
    """The one observation/action space shared by ``agents`` (a shared policy needs one)."""
    getter: Callable[[str], gym.Space] = getattr(env, f"{kind}_space")
    spaces = [getter(a) for a in agents]
    for a, s in zip(agents, spaces):
        if s != spaces[0]:
            raise TeamSpecError(
                f"agents of one team share a policy, so they need one {kind} space: "
                f"{agents[0]} has {spaces[0]}, {a} has {s}"
            )
    return spaces[0]


# --- env faults ---------------------------------------------------------------------------
STEP_RETURNS = ("observations", "rewards", "terminations", "truncations", "infos")


def describe_exception(exc: BaseException, limit: int = 240) -> str:
    """``ValueError('boom')``: the exception's repr on one line, shortened past ``limit``."""
    text = " ".join(repr(exc).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def all_finite(arr: np.ndarray) -> bool:
    """Whether a float array holds no NaN or inf (arrays of other dtypes always do)."""
    return arr.dtype.kind != "f" or bool(np.isfinite(arr).all())


def nonfinite_kind(values: Any) -> str:
    """``"NaN"``, ``"inf"`` or ``"-inf"``: the first non-finite number of ``values``."""
    a = np.asarray(values, dtype=np.float64).reshape(-1)
    bad = a[~np.isfinite(a)]
    if not len(bad):
        return "finite"
    return "NaN" if np.isnan(bad[0]) else ("inf" if bad[0] > 0 else "-inf")


def first_nonfinite_row(rows: np.ndarray) -> int | None:
    """Index of the first row (axis 0) of ``rows`` holding a NaN or inf, or None."""
    flat = np.asarray(rows).reshape(len(rows), -1)
    bad = np.flatnonzero(~np.isfinite(flat).all(axis=1))
    return int(bad[0]) if len(bad) else None


def make_pack_env(
    pack: EnvPack,
    params: PluginParams,
    render_mode: str | None = None,
    wrappers: Sequence[WrapperSpec] = (),
) -> ParallelEnv:
    """``pack.make_env(params)`` wrapped in ``wrappers`` (``env.wrappers``, in order); an
    exception of the env's constructor is an EnvError naming the pack (a SpwrapError, such as
    a ConfigError of the pack or of a wrapper that does not fit, is left as it is)."""
    try:
        env = pack.make_env(params, render_mode=render_mode)
    except SpwrapError:
        raise
    except Exception as exc:
        raise EnvError(
            f"env pack {pack.name!r} could not make its env: it raised {describe_exception(exc)}"
        ) from exc
    if not wrappers:
        return env
    try:
        return apply_wrappers(env, wrappers)
    except BaseException:
        env.close()
        raise


_HERE = Path(__file__).resolve().parent
#: the files of the stepping core: this module and the self-play VecEnvs
_CORE = frozenset(
    str(path)
    for path in (
        _HERE / "copies.py",
        *(_HERE / "vec" / n for n in ("selfplay.py", "batched.py", "gym_view.py")),
    )
)


def as_env_error(exc: BaseException) -> EnvError | None:
    """``exc`` as an :class:`EnvError` when it is one, or when it came out of the stepping
    core (raised while an env was stepped or reset, by the env or by what it returned);
    ``None`` for any other exception (a bug elsewhere keeps its traceback)."""
    if isinstance(exc, EnvError):
        return exc
    if isinstance(exc, SpwrapError) or not isinstance(exc, Exception):
        return None
    frames = list(traceback.walk_tb(exc.__traceback__))
    if not any(str(Path(f.f_code.co_filename).resolve()) in _CORE for f, _ in frames):
        return None
    f, line = frames[-1]
    where = f"{Path(f.f_code.co_filename).name}:{line} in {f.f_code.co_name}()"
    return EnvError(f"stepping the env failed with {describe_exception(exc)} (at {where})")


def _what(value: Any) -> str:
    if isinstance(value, (tuple, list)):
        return f"{len(value)} values"
    return f"a {type(value).__name__}"


def _shape_of(value: Any) -> tuple[int, ...] | None:
    shape = getattr(value, "shape", None)
    if shape is not None:
        return tuple(shape)
    try:
        return np.shape(value)
    except ValueError:  # ragged
        return None


@dataclass
class StepOutcome:
    """What one env step of a match produced."""

    rewards: dict[str, float]
    done: bool
    result: EpisodeResult | None = None
    winner: str | None = None
    final_obs: dict[str, np.ndarray] = field(default_factory=dict)
    truncated: dict[str, bool] = field(default_factory=dict)


def call_env(where: str, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
    """``fn(*args, **kwargs)``, an env's method; what it raises becomes one :class:`EnvError`
    line naming ``where`` (``"step() at step 5 of copy 3"``)."""
    try:
        return fn(*args, **kwargs)
    except SpwrapError:
        raise
    except Exception as exc:
        raise EnvError(f"env raised {describe_exception(exc)} in {where}") from exc


class EnvCopy:
    """One env copy during an episode.

    Every fault of the env is an :class:`~spwrap.errors.EnvError` of one line naming
    ``where`` (``"copy 3"``) and the step: an exception of ``reset()``/``step()``, the old gym
    API (``reset`` returning only observations, ``step`` returning 4 values), values that are
    not dicts keyed by agent, an observation whose shape is not its Box space's, and (with
    ``check_finite``) a NaN or infinite reward. Non-finite observations are checked by the
    owner on its batched arrays (one ``np.isfinite`` per step), see :meth:`at`.
    """

    def __init__(
        self,
        env: ParallelEnv,
        teams: dict[str, list[str]],
        learner: str,
        outcome: OutcomeRule = higher_return,
        where: str = "copy 0",
        check_finite: bool = True,
    ) -> None:
        self.env = env
        self.teams = teams
        self.learner = learner
        self.outcome = outcome
        self.where = where
        self.check_finite = check_finite
        self.opponents: dict[str, tuple[str, Opponent]] = {}
        self.obs: dict[str, np.ndarray] = {}
        self.alive: set[str] = set()
        self.returns: dict[str, float] = {}
        self.terminated: dict[str, bool] = {}
        self.truncated: dict[str, bool] = {}
        self.infos: dict[str, dict[str, Any]] = {}
        self.length = 0
        self._shapes: dict[str, tuple[int, ...]] = {}
        for a in env.possible_agents:
            space = self._call("observation_space()", env.observation_space, a)
            if isinstance(space, gym.spaces.Box):
                self._shapes[a] = tuple(space.shape)

    def at(self) -> str:
        """Where the match is now: ``"at step 57 of copy 3"``, or ``"after reset() of copy 3"``."""
        if self.length == 0:
            return f"after reset() of {self.where}"
        return f"at step {self.length} of {self.where}"

    def _call(self, what: str, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        return call_env(f"{what} of {self.where}", fn, *args, **kwargs)

    def _check_shapes(self, obs: dict[str, Any]) -> None:
        shapes = self._shapes
        for a, o in obs.items():
            want = shapes.get(a)
            if want is not None and _shape_of(o) != want:
                got = _shape_of(o)
                got_text = "a ragged sequence" if got is None else f"shape {got}"
                raise EnvError(
                    f"observation of {a} has {got_text}, not {want} of its "
                    f"observation_space, {self.at()}"
                )

    def set_opponents(self, pool: OpponentSource) -> None:
        self.opponents = {t: pool.pick(t) for t in self.teams if t != self.learner}

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> None:
        out = self._call("reset()", self.env.reset, seed=seed, options=options or None)
        if isinstance(out, Mapping):
            raise EnvError(
                f"env.reset() of {self.where} returned only the observations, not "
                f"(observations, infos): the old gym API; spwrap needs PettingZoo's "
                f"parallel API"
            )
        if not isinstance(out, (tuple, list)) or len(out) != 2:
            raise EnvError(
                f"env.reset() of {self.where} returned {_what(out)}, not the pair "
                f"(observations, infos) of PettingZoo's parallel API"
            )
        obs, infos = out
        for name, value in (("observations", obs), ("infos", infos)):
            if not isinstance(value, Mapping):
                raise EnvError(
                    f"env.reset() of {self.where} returned its {name} as "
                    f"{_what(value)}, not a dict keyed by agent"
                )
        self.length = 0
        self.obs = dict(obs)
        try:
            self.infos = {a: dict(i) for a, i in infos.items()}
        except (TypeError, ValueError):
            raise EnvError(
                f"env.reset() of {self.where} returned an info that is not a dict"
            ) from None
        self.alive = set(self.env.agents)
        missing = sorted(a for a in self.alive if a not in self.obs)
        if missing:
            raise EnvError(f"env.reset() of {self.where} returned no observation for {missing[0]}")
        self._check_shapes(self.obs)
        self.returns = {a: 0.0 for a in self.env.possible_agents}
        self.terminated, self.truncated = {}, {}

    def opponent_agents(self) -> list[tuple[str, str, Opponent]]:
        """(team, agent, opponent) for every living opponent agent."""
        return [
            (team, a, opp)
            for team, (_, opp) in self.opponents.items()
            for a in self.teams[team]
            if a in self.alive
        ]

    def step(self, actions: dict[str, Any]) -> StepOutcome:
        """Step the env with actions for the living agents (others are dropped)."""
        acting = set(self.alive)
        actions = {a: act for a, act in actions.items() if a in acting}
        n = self.length + 1
        out = self._call(f"step() at step {n}", self.env.step, actions)
        if not isinstance(out, (tuple, list)) or len(out) != 5:
            hint = (
                ": the old gym API (one done flag); PettingZoo's parallel API returns "
                if isinstance(out, (tuple, list)) and len(out) == 4
                else ", not the 5 of "
            )
            raise EnvError(
                f"env.step() at step {n} of {self.where} returned {_what(out)}{hint}"
                f"(observations, rewards, terminations, truncations, infos)"
            )
        obs, rewards, terms, truncs, infos = out
        for name, value in zip(STEP_RETURNS, out):
            if not isinstance(value, dict) and not isinstance(value, Mapping):
                raise EnvError(
                    f"env.step() at step {n} of {self.where} returned its {name} as "
                    f"{_what(value)}, not a dict keyed by agent"
                )
        self.length = n
        self._check_shapes(obs)
        self.obs.update(obs)
        # Agents that left earlier are masked: whatever an env still reports for them is 0.
        step_rewards: dict[str, float] = {}
        total = 0.0
        try:
            for a, r in rewards.items():
                if a in acting:
                    r = step_rewards[a] = float(r)
                    total += r
                    self.returns[a] = self.returns.get(a, 0.0) + r
        except (TypeError, ValueError):
            raise EnvError(f"reward of {a} is {r!r}, not a number, {self.at()}") from None
        if self.check_finite and not math.isfinite(total):
            for a, r in step_rewards.items():
                if not math.isfinite(r):
                    raise EnvError(f"reward of {a} is {nonfinite_kind(r)} {self.at()}")
        try:
            for a, i in infos.items():
                self.infos[a] = dict(i)
        except (TypeError, ValueError):
            raise EnvError(f"info of {a} is {_what(i)}, not a dict, {self.at()}") from None
        for a in list(self.alive):
            if terms.get(a, False) or truncs.get(a, False):
                self.terminated[a] = bool(terms.get(a, False))
                self.truncated[a] = bool(truncs.get(a, False)) and not self.terminated[a]
                self.alive.discard(a)
        self.alive &= set(self.env.agents)
        if self.alive:
            return StepOutcome(step_rewards, done=False)
        result = EpisodeResult(
            teams=self.teams,
            returns=dict(self.returns),
            length=self.length,
            terminated=dict(self.terminated),
            final_infos=dict(self.infos),
        )
        return StepOutcome(
            step_rewards,
            done=True,
            result=result,
            winner=self.outcome(result),
            final_obs=dict(self.obs),
            truncated=dict(self.truncated),
        )

    def outcome_info(self, agent: str, winner: str | None) -> dict[str, Any]:
        """The per-slot ``outcome`` info of a finished episode (:func:`outcome_record`)."""
        return outcome_record(
            learner=self.learner,
            winner=winner,
            length=self.length,
            opponents={t: label for t, (label, _) in self.opponents.items()},
            team_returns={
                t: float(np.mean([self.returns.get(a, 0.0) for a in ags]))
                for t, ags in self.teams.items()
            },
            agent_return=self.returns.get(agent, 0.0),
        )


def outcome_record(
    learner: str,
    winner: str | None,
    length: int,
    opponents: Mapping[str, str],
    team_returns: Mapping[str, float],
    agent_return: float,
) -> dict[str, Any]:
    """The ``outcome`` info of one learner agent at the end of an episode, as every
    self-play view reports it (the trainer reads it from SB3's infos).

    Args:
        learner: the learner team.
        winner: the winning team, or None for a draw.
        length: the episode's env steps.
        opponents: opponent team -> the label of what played it (a version id, an ensemble's
            ids joined by ``&``, ``scripted:NAME``).
        team_returns: team -> the mean return of its agents.
        agent_return: this learner agent's return.
    """
    return {
        "winner": winner,
        "win": winner == learner,
        "draw": winner is None,
        "length": int(length),
        "opponents": dict(opponents),
        "returns": dict(team_returns),
        "agent_return": float(agent_return),
    }


def space_shape(space: gym.Space) -> tuple[int, ...]:
    """The shape of a Box or Discrete ``space`` (``()`` for Discrete)."""
    if space.shape is None:
        raise TeamSpecError(f"{space} has no shape: spwrap needs Box or Discrete spaces")
    return tuple(space.shape)


def zeros_like_space(space: gym.Space) -> np.ndarray:
    """An all-zero value of ``space`` (the masked observation of an agent that left)."""
    return np.zeros(space_shape(space), dtype=space.dtype)
