"""Teams: which agent ids one policy plays, and who won an episode.

Example:
    >>> spec = TeamSpec({"predator": "adversary_*", "prey": ["agent_0"]})
    >>> spec.resolve(["adversary_0", "adversary_1", "agent_0"])
    {'predator': ['adversary_0', 'adversary_1'], 'prey': ['agent_0']}
"""

from __future__ import annotations

import fnmatch
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from spwrap.errors import TeamSpecError

Patterns = str | Sequence[str]


def _as_patterns(value: Patterns) -> list[str]:
    if isinstance(value, str):
        return [p.strip() for p in value.split(",") if p.strip()]
    return [str(p) for p in value]


class TeamSpec:
    """Team name -> agent ids, as explicit lists or glob patterns (``fnmatch``).

    Args:
        teams: for each team, a pattern string (comma-separated patterns allowed) or a list
            of patterns/ids. Order of the mapping is the default ``team_order``.
    """

    def __init__(self, teams: Mapping[str, Patterns]) -> None:
        if not teams:
            raise TeamSpecError("a TeamSpec needs at least two teams; got none")
        self.patterns: dict[str, list[str]] = {t: _as_patterns(p) for t, p in teams.items()}

    @property
    def names(self) -> list[str]:
        return list(self.patterns)

    def resolve(self, agent_ids: Sequence[str]) -> dict[str, list[str]]:
        """Map each team to its agents, in the env's agent order.

        Raises:
            TeamSpecError: a pattern matches nothing, two teams share an agent, an agent is in
                no team, a team has no agent, or there are fewer than two teams.
        """
        ids = list(agent_ids)
        shown = ", ".join(ids)
        if len(self.patterns) < 2:
            raise TeamSpecError(
                f"self-play needs at least two teams, got {self.names}; the env's agents: {shown}"
            )
        owner: dict[str, str] = {}
        teams: dict[str, list[str]] = {}
        for team, patterns in self.patterns.items():
            if not patterns:
                raise TeamSpecError(f"team {team!r} has no agent pattern; the env's agents: {shown}")
            members: list[str] = []
            for pattern in patterns:
                hits = [a for a in ids if fnmatch.fnmatchcase(a, pattern)]
                if not hits:
                    raise TeamSpecError(
                        f"team {team!r}: pattern {pattern!r} matches no agent; "
                        f"the env's agents: {shown}"
                    )
                members += [a for a in hits if a not in members]
            for a in members:
                if a in owner:
                    raise TeamSpecError(
                        f"agent {a!r} is in both team {owner[a]!r} and team {team!r}; "
                        f"the env's agents: {shown}"
                    )
                owner[a] = team
            teams[team] = [a for a in ids if a in members]
        missing = [a for a in ids if a not in owner]
        if missing:
            raise TeamSpecError(
                f"agents {missing} are in no team; the env's agents: {shown}; "
                f"teams: {self.patterns}"
            )
        return teams

    def __repr__(self) -> str:
        return f"TeamSpec({self.patterns!r})"


@dataclass
class EpisodeResult:
    """What an outcome rule sees of a finished episode.

    Attributes:
        teams: team -> agent ids.
        returns: agent id -> undiscounted return of the episode.
        length: number of env steps of the episode.
        terminated: agent id -> whether it ended by termination (not the time limit).
        final_infos: agent id -> the last info dict the env gave that agent.
    """

    teams: dict[str, list[str]]
    returns: dict[str, float]
    length: int
    terminated: dict[str, bool] = field(default_factory=dict)
    final_infos: dict[str, dict[str, Any]] = field(default_factory=dict)

    def team_returns(self) -> dict[str, float]:
        """Mean return of each team's agents."""
        return {
            t: sum(self.returns.get(a, 0.0) for a in agents) / max(1, len(agents))
            for t, agents in self.teams.items()
        }


OutcomeRule = Callable[[EpisodeResult], "str | None"]


def higher_return(result: EpisodeResult) -> str | None:
    """Default outcome rule: a ``winner`` an env put in its final infos, else the team with
    the strictly highest mean return; ``None`` (a draw) on a tie."""
    for info in result.final_infos.values():
        winner = info.get("winner") if isinstance(info, dict) else None
        if winner is not None:
            return str(winner)
    means = result.team_returns()
    best = max(means.values())
    leaders = [t for t, r in means.items() if r == best]
    return leaders[0] if len(leaders) == 1 else None
