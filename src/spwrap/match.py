"""One running episode of a ParallelEnv seen from a learner team: the shared core of
:class:`~spwrap.selfplay.SelfPlayVecEnv` and the single-copy :class:`~spwrap.gym_view.SelfPlayEnv`.

A match keeps the last observation of every agent, who is still alive, the returns so far,
and which opponent plays each opponent team. It does not choose opponent actions itself: its
owner batches them across matches and hands the full action dict to :meth:`Match.step`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import gymnasium as gym
import numpy as np
from pettingzoo import ParallelEnv

from spwrap.envpack import Opponent
from spwrap.errors import TeamSpecError
from spwrap.teams import EpisodeResult, OutcomeRule, TeamSpec, higher_return


class OpponentPool(Protocol):
    """Hands out the opponent that plays a team for the next episode (or rollout)."""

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
            raise TeamSpecError(f"no opponent given for team {team!r}; "
                                f"given: {sorted(self.opponents)}") from None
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


@dataclass
class StepOutcome:
    """What one env step of a match produced."""

    rewards: dict[str, float]
    done: bool
    result: EpisodeResult | None = None
    winner: str | None = None
    final_obs: dict[str, np.ndarray] = field(default_factory=dict)
    truncated: dict[str, bool] = field(default_factory=dict)


class Match:
    """One env copy during an episode."""

    def __init__(self, env: ParallelEnv, teams: dict[str, list[str]], learner: str,
                 outcome: OutcomeRule = higher_return) -> None:
        self.env = env
        self.teams = teams
        self.learner = learner
        self.outcome = outcome
        self.opponents: dict[str, tuple[str, Opponent]] = {}
        self.obs: dict[str, np.ndarray] = {}
        self.alive: set[str] = set()
        self.returns: dict[str, float] = {}
        self.terminated: dict[str, bool] = {}
        self.truncated: dict[str, bool] = {}
        self.infos: dict[str, dict[str, Any]] = {}
        self.length = 0

    def set_opponents(self, pool: OpponentPool) -> None:
        self.opponents = {t: pool.pick(t) for t in self.teams if t != self.learner}

    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> None:
        obs, infos = self.env.reset(seed=seed, options=options or None)
        self.obs = dict(obs)
        self.infos = {a: dict(i) for a, i in infos.items()}
        self.alive = set(self.env.agents)
        self.returns = {a: 0.0 for a in self.env.possible_agents}
        self.terminated, self.truncated = {}, {}
        self.length = 0

    def opponent_agents(self) -> list[tuple[str, str, Opponent]]:
        """(team, agent, opponent) for every living opponent agent."""
        return [(team, a, opp) for team, (_, opp) in self.opponents.items()
                for a in self.teams[team] if a in self.alive]

    def step(self, actions: dict[str, Any]) -> StepOutcome:
        """Step the env with actions for the living agents (others are dropped)."""
        acting = set(self.alive)
        actions = {a: act for a, act in actions.items() if a in acting}
        obs, rewards, terms, truncs, infos = self.env.step(actions)
        self.length += 1
        self.obs.update(obs)
        # Agents that left earlier are masked: whatever an env still reports for them is 0.
        rewards = {a: r for a, r in rewards.items() if a in acting}
        for a, r in rewards.items():
            self.returns[a] = self.returns.get(a, 0.0) + float(r)
        for a, i in infos.items():
            self.infos[a] = dict(i)
        for a in list(self.alive):
            if terms.get(a, False) or truncs.get(a, False):
                self.terminated[a] = bool(terms.get(a, False))
                self.truncated[a] = bool(truncs.get(a, False)) and not self.terminated[a]
                self.alive.discard(a)
        self.alive &= set(self.env.agents)
        step_rewards = {a: float(r) for a, r in rewards.items()}
        if self.alive:
            return StepOutcome(step_rewards, done=False)
        result = EpisodeResult(teams=self.teams, returns=dict(self.returns), length=self.length,
                               terminated=dict(self.terminated), final_infos=dict(self.infos))
        return StepOutcome(step_rewards, done=True, result=result, winner=self.outcome(result),
                           final_obs=dict(self.obs), truncated=dict(self.truncated))

    def outcome_info(self, agent: str, winner: str | None) -> dict[str, Any]:
        """The per-slot ``outcome`` info of a finished episode."""
        return {
            "winner": winner,
            "win": winner == self.learner,
            "draw": winner is None,
            "length": self.length,
            "opponents": {t: label for t, (label, _) in self.opponents.items()},
            "returns": {t: float(np.mean([self.returns.get(a, 0.0) for a in ags]))
                        for t, ags in self.teams.items()},
            "agent_return": self.returns.get(agent, 0.0),
        }
