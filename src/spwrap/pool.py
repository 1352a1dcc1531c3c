"""The opponent pool of one learner: samplers over the archive, picks recorded.

For every opponent team the pool holds a sampler and its seeded generator. At each switch it
asks the sampler for version(s) of that team (over every population's versions: one shared
archive) and hands out the frozen policy from the archive's LRU cache.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from spwrap.archive import Archive
from spwrap.envpack import Opponent
from spwrap.samplers import Sampler


def generator_state(rng: np.random.Generator) -> dict[str, Any]:
    return dict(rng.bit_generator.state)


def restore_generator(state: dict[str, Any]) -> np.random.Generator:
    bitgen = getattr(np.random, state["bit_generator"])()
    bitgen.state = state
    return np.random.Generator(bitgen)


class ArchivePool:
    """An :class:`~spwrap.match.OpponentPool` drawing from the archive.

    Args:
        archive: the run's archive.
        samplers: opponent team -> its sampler.
        rngs: opponent team -> the generator that sampler draws with.
        policy_seed: seed of the frozen policies' action noise.
    """

    def __init__(self, archive: Archive, samplers: dict[str, Sampler],
                 rngs: dict[str, np.random.Generator], policy_seed: int = 0) -> None:
        self.archive = archive
        self.samplers = samplers
        self.rngs = rngs
        self.policy_seed = policy_seed
        self.context: tuple[int, str, int, str] = (-1, "", 0, "")
        self.picks: list[tuple[int, str, int, str, str, str]] = []

    def pick(self, team: str) -> tuple[str, Opponent]:
        versions = self.archive.versions(team)
        chosen = self.samplers[team].pick(versions, self.rngs[team])
        if len(chosen) != 1:
            raise NotImplementedError("ensembles of several versions are not supported yet")
        v = chosen[0]
        self.picks.append((*self.context, team, v.id))
        return v.id, self.archive.policy(v.id, seed=self.policy_seed)

    def take_picks(self) -> list[tuple[int, str, int, str, str, str]]:
        """The picks recorded since the last call (and forget them)."""
        picks, self.picks = self.picks, []
        return picks

    def state_dict(self) -> dict[str, Any]:
        return {team: {"sampler": s.state_dict(), "rng": generator_state(self.rngs[team])}
                for team, s in self.samplers.items()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for team, st in state.items():
            self.samplers[team].load_state_dict(st.get("sampler", {}))
            self.rngs[team] = restore_generator(st["rng"])
