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


def _prefix_groups(ids: Sequence[str]) -> list[tuple[str, str]]:
    """``[("adversary", "adversary_*"), ("agent", "agent_*")]``: agents grouped by the part
    of their id before the last ``_``."""
    groups: dict[str, None] = {}
    for a in ids:
        if "_" not in a:
            return []
        groups[a.rsplit("_", 1)[0]] = None
    return [(g, f"{g}_*") for g in groups]


def _suggest(agents: Sequence[str], ids: Sequence[str]) -> str:
    """A glob pattern matching exactly ``agents`` among ``ids`` if one prefix does, else the
    ids comma-separated."""
    groups = _prefix_groups(agents)
    if len(groups) == 1:
        pattern = groups[0][1]
        if [a for a in ids if fnmatch.fnmatchcase(a, pattern)] == list(agents):
            return pattern
    return ",".join(agents)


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
                no team, a team has no agent, or there are fewer than two teams; the message
                lists the env's agents and suggests patterns.
        """
        ids = list(agent_ids)
        shown = ", ".join(ids)
        owner: dict[str, str] = {}
        teams: dict[str, list[str]] = {}
        for team, patterns in self.patterns.items():
            if not patterns:
                free = [
                    a
                    for a in ids
                    if not any(
                        fnmatch.fnmatchcase(a, p)
                        for t, ps in self.patterns.items()
                        if t != team
                        for p in ps
                    )
                ]
                raise TeamSpecError(
                    f"team {team!r} has no agent pattern: give it agent ids or glob patterns "
                    f"(e.g. {_suggest(free or ids, ids)!r}); the env's agents: {shown}"
                )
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
            have = "; ".join(f"{t}: {', '.join(m)}" for t, m in teams.items())
            raise TeamSpecError(
                f"agents {missing} are in no team, and every agent must be in a team ({have}); "
                f"add a team for them, e.g. teams.NAME={_suggest(missing, ids)!r}; "
                f"the env's agents: {shown}"
            )
        if len(teams) < 2:
            groups = _prefix_groups(ids)
            example = (
                " ".join(f"teams.{g}={p!r}" for g, p in groups)
                if len(groups) >= 2
                else f"teams.A={ids[0]!r} teams.B={','.join(ids[1:]) or 'AGENT'!r}"
            )
            raise TeamSpecError(
                f"self-play needs at least two teams, got {self.names} (team {self.names[0]!r} "
                f"has every agent); give each side its own team, e.g. {example}; "
                f"the env's agents: {shown}"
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
