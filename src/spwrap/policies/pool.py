"""The opponent pool of one learner: samplers over the archive, picks recorded.

For every opponent team the pool holds a sampler and its seeded generator. At each switch it
asks the sampler for version(s) of that team (over every population's versions: one shared
archive), or with ``scripted_ratio`` plays one of the env pack's scripted bots, and hands out
the opponent: a frozen policy from the archive's LRU cache, an ensemble of several, or a bot.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np

from spwrap.plugins.envpack import Opponent
from spwrap.plugins.sampler import Sampler
from spwrap.policies.frozen import EnsembleOpponent, FrozenPolicy
from spwrap.policies.outcomes import ENSEMBLE_SEP, WinStats
from spwrap.storage.archive import Archive

SCRIPTED_PREFIX = "scripted:"

#: ``(opponent team, version ids, episodes) -> {version id: learner win rate}``: an online
#: tournament of the current learner, for samplers that need one.
Evaluator = Callable[[str, list[str], int], dict[str, float]]


class PickContext(NamedTuple):
    """Who is picking: the phase the picks of a pool are recorded under."""

    round: int
    team: str
    population: int
    learner_version: str


class Pick(NamedTuple):
    """One opponent pick, a row of ``picks`` in ``run.db`` (columns in this order)."""

    round: int
    team: str
    population: int
    learner_version: str
    opponent_team: str
    opponent_version: str


def generator_state(rng: np.random.Generator) -> dict[str, Any]:
    return dict(rng.bit_generator.state)


def restore_generator(state: dict[str, Any]) -> np.random.Generator:
    bitgen = getattr(np.random, state["bit_generator"])()
    bitgen.state = state
    return np.random.Generator(bitgen)


class TeamContext:
    """What the sampler of one opponent team may ask of the run: the
    :class:`~spwrap.plugins.sampler.SamplerContext` the pool binds to it (checked where it binds)."""

    def __init__(self, pool: ArchivePool, opponent_team: str) -> None:
        self.pool = pool
        self.opponent_team = opponent_team

    @property
    def learner_team(self) -> str:
        return self.pool.learner_team

    @property
    def population(self) -> int:
        return self.pool.population

    def win_stats(self) -> dict[str, tuple[int, int]]:
        return self.pool.win_stats.get(self.opponent_team, {})

    def evaluate(self, version_ids: Sequence[str], episodes: int) -> dict[str, float]:
        if self.pool.evaluator is None:
            raise RuntimeError("this pool has no evaluator for online tournaments")
        return self.pool.evaluator(self.opponent_team, list(version_ids), episodes)


class ArchivePool:
    """A learner's opponent pool: an :class:`~spwrap.env.copies.OpponentSource` whose samplers
    draw versions from the archive.

    Args:
        archive: the run's archive.
        samplers: opponent team -> its sampler.
        rngs: opponent team -> the generator that sampler draws with.
        learner_team: the team this pool's opponents play against.
        population: the learner's population index.
        bots: opponent team -> scripted bot name -> bot (for ``sampler.scripted``).
        evaluator: an online tournament (:data:`Evaluator`), for samplers that run one.

    Before a phase's picks the trainer sets :attr:`context` (a :class:`PickContext`); each
    pick is recorded as a :class:`Pick` until :meth:`take_picks`.
    """

    def __init__(
        self,
        archive: Archive,
        samplers: dict[str, Sampler],
        rngs: dict[str, np.random.Generator],
        learner_team: str = "",
        population: int = 0,
        bots: dict[str, dict[str, Opponent]] | None = None,
        evaluator: Evaluator | None = None,
    ) -> None:
        self.archive = archive
        self.samplers = samplers
        self.rngs = rngs
        self.learner_team = learner_team
        self.population = population
        self.bots = bots or {}
        self.evaluator = evaluator
        self.win_stats: WinStats = {}
        self.context = PickContext(-1, learner_team, population, "")
        self.picks: list[Pick] = []
        for team, sampler in samplers.items():
            sampler.bind(TeamContext(self, team))

    def prepare(self, round: int) -> None:
        """Start of a phase: let stateful samplers refresh (online tournaments)."""
        for team, sampler in self.samplers.items():
            sampler.prepare(round, self.archive.versions(team))

    def pick(self, team: str) -> tuple[str, Opponent]:
        sampler, rng = self.samplers[team], self.rngs[team]
        params = sampler.params
        if params.scripted and params.scripted_ratio > 0 and rng.random() < params.scripted_ratio:
            name = params.scripted[int(rng.integers(len(params.scripted)))]
            label = SCRIPTED_PREFIX + name
            self.picks.append(Pick(*self.context, team, label))
            return label, self.bots[team][name]
        chosen = sampler.pick(self.archive.versions(team), rng)
        policies: list[FrozenPolicy] = []
        for v in chosen:
            self.picks.append(Pick(*self.context, team, v.id))
            policy = self.archive.policy(v.id)
            # Noise seeded by the pick, so a resumed run plays exactly as an unbroken one.
            policy.seed(int(rng.integers(2**32)))
            policies.append(policy)
        if len(policies) == 1:
            return chosen[0].id, policies[0]
        return (
            ENSEMBLE_SEP.join(v.id for v in chosen),
            EnsembleOpponent(policies, seed=int(rng.integers(2**32))),
        )

    def take_picks(self) -> list[Pick]:
        """The picks recorded since the last call (and forget them)."""
        picks, self.picks = self.picks, []
        return picks

    def state_dict(self) -> dict[str, Any]:
        return {
            team: {"sampler": s.state_dict(), "rng": generator_state(self.rngs[team])}
            for team, s in self.samplers.items()
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for team, st in state.items():
            self.samplers[team].load_state_dict(st.get("sampler", {}))
            self.rngs[team] = restore_generator(st["rng"])
