"""The normalised performance P of a team in a match, and the notice of matches whose
episodes were all one episode.

:class:`Scorer` turns a :class:`~.engine.match_types.MatchResult` into the performance P in [0, 1]
that tournaments, crosstests and the gauntlet compare (thesis 3.3).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from spwrap.errors import ConfigError
from spwrap.evaluation.engine.match_types import MatchResult

if TYPE_CHECKING:
    from spwrap.evaluation.engine.evalrun import EnvContext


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
    """The :class:`Scorer` of ``metric`` (``win`` or ``length``) on ``env``."""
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


class IdenticalEpisodes(UserWarning):
    """Every episode of some matches was the same episode (shown once per command)."""


def identical_notice(
    results: Sequence[MatchResult], env: EnvContext, deterministic: bool
) -> str | None:
    """One line when every episode of a match of ``results`` came out the same (a fixed
    start and deterministic policies play one game ``n`` times), with the way out; ``None``
    when no match of more than one episode did, or when the env's starts are random
    (``randomize=true``): there the same outcome is a different game with the same end,
    such as a prey never caught from any start."""
    fields = type(env.params).model_fields
    if "randomize" in fields and getattr(env.params, "randomize", None) is True:
        return None
    several = [r for r in results if len(r.outcomes) > 1]
    same = [r for r in several if r.all_identical()]
    if not same:
        return None
    ways = []
    if "randomize" in fields and getattr(env.params, "randomize", None) is False:
        ways.append("env.randomize=true (random starts)")
    if deterministic:
        ways.append("deterministic=false (sampled actions)")
    way = (
        "; for episodes that differ use " + " or ".join(ways)
        if ways
        else "; the env and the policies leave nothing to chance here, so episodes=1 says as much"
    )
    return (
        f"in {len(same)} of {len(several)} matches every episode was the same episode "
        f"(the counts are of one game played {len(same[0].outcomes)} times){way}"
    )


def warn_identical(results: Sequence[MatchResult], env: EnvContext, deterministic: bool) -> None:
    """Warn once (:class:`IdenticalEpisodes`) with :func:`identical_notice`, if it has one."""
    msg = identical_notice(results, env, deterministic)
    if msg is not None:
        warnings.warn(msg, IdenticalEpisodes, stacklevel=3)
