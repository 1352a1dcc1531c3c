"""The ``recent_weighted`` opponent sampler: newer versions are drawn more often.

A version with index ``i`` (0 for a team's initial policy, then one more per saved version)
is drawn with probability proportional to ``(i + 1) ** power``: with the default ``power=1``
the probability grows linearly with the index, so of 4 versions the newest is played 4 times
as often as the initial one (``0.1, 0.2, 0.3, 0.4``); ``power=0`` is uniform, and a large
power approaches ``latest``. With several learners per team (``population_size``) versions of
the same index weigh the same. Like every spwrap sampler it also takes ``latest_ratio``,
``scripted`` and ``scripted_ratio``.

Select it with ``sampler=recent_weighted sampler.power=2``.

Example:
    >>> recent_weights([0, 1, 2, 3], power=1.0).tolist()
    [0.1, 0.2, 0.3, 0.4]
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydantic import Field

from spwrap import Sampler, SamplerParams, SamplerSpec, VersionInfo


class RecentWeightedParams(SamplerParams):
    """Parameters of ``recent_weighted`` (besides those every sampler takes)."""

    power: float = Field(
        1.0,
        ge=0.0,
        le=32.0,
        description="weight of version index i is (i + 1) ** power: 1 linear, 0 uniform",
    )


def recent_weights(indices: Sequence[int], power: float) -> np.ndarray:
    """Probabilities of the versions with these indices, ``(i + 1) ** power`` normalised."""
    w = (np.asarray(indices, dtype=np.float64) + 1.0) ** power
    return w / w.sum()


class RecentWeighted(Sampler):
    """Draws version ``i`` with probability proportional to ``(i + 1) ** power``.

    Stateless: the pick depends only on the archive and the seeded generator spwrap gives it,
    so a resumed run makes the same picks.
    """

    Params = RecentWeightedParams

    def choose(
        self, versions: Sequence[VersionInfo], rng: np.random.Generator
    ) -> list[VersionInfo]:
        p = recent_weights([v.idx for v in versions], self.params.power)
        return [versions[int(rng.choice(len(versions), p=p))]]


SPEC = SamplerSpec(
    "recent_weighted",
    RecentWeighted,
    RecentWeightedParams,
    doc="version i drawn with probability proportional to (i + 1) ** power "
    "(linear in the index by default)",
)
