"""The numbers a results page states about groups of runs, computed once: the gauntlet's
levels (first, peak and last version against each reference, over seeds), the pairs of groups
whose crosstest intervals separate, the progress scores and the cost of a run.

The page's tables (:mod:`.page`), its answer paragraph (:mod:`.answer`) and the stall
hypotheses (:mod:`.stall`) read these, so a number said in words is the number in a table.

Example:
    >>> from spwrap.evaluation.stats import mean_ci
    >>> above(mean_ci([0.5, 0.6, 0.7]), mean_ci([0.0, 0.1, 0.2]))
    True
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from spwrap.evaluation.stats import MeanCI, mean_ci

__all__ = [
    "RATE",
    "Level",
    "above",
    "cost",
    "fmt",
    "fmt_ci",
    "gauntlet_levels",
    "progress_scores",
    "separations",
]

#: The gauntlet's reference that is not a scripted bot.
RANDOM = "random"


@dataclass(frozen=True)
class Level:
    """One team of a group against one reference: the mean over seeds of the first version's
    win rate, of each run's best (peak) and of its last version, with the last's interval."""

    team: str
    reference: str
    first: float
    peak: float
    last: MeanCI

    @property
    def scripted(self) -> bool:
        """A scripted bot of the pack (not the uniformly random policy)."""
        return self.reference != RANDOM


def fmt(x: float | None) -> str:
    """``0.125`` (3 decimals), ``-`` for a missing value."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.3f}"


def fmt_ci(s: MeanCI, bounds: tuple[float, float] | None = None) -> str:
    """``[0.100, 0.300]``; ``undefined (n=1)`` for a single run. With ``bounds`` (the range
    of a rate, ``(0, 1)``) the interval is clipped to it: a Student-t interval over three
    seeds can reach past what the value can be."""
    iv = s.interval
    if iv is None:
        return "undefined (n=1)"
    lo, hi = iv
    if bounds is not None:
        lo, hi = max(lo, bounds[0]), min(hi, bounds[1])
    return f"[{lo:.3f}, {hi:.3f}]"


#: The range of a win rate and of a progress score.
RATE = (0.0, 1.0)


def gauntlet_levels(gauntlets: Sequence[Mapping[str, Any]]) -> list[Level]:
    """The levels of a group from its runs' gauntlets (``GauntletResult.as_dict()``), per
    team and reference in the gauntlet's order; a team or reference that some run lacks is
    left out."""
    if not gauntlets:
        return []
    out = []
    for team, d in gauntlets[0]["teams"].items():
        for ref in d["references"]:
            curves = [
                g["teams"][team]["references"][ref]["win_rate"]
                for g in gauntlets
                if ref in g["teams"].get(team, {}).get("references", {})
            ]
            if len(curves) < len(gauntlets) or not all(curves):
                continue
            out.append(
                Level(
                    team,
                    ref,
                    float(np.mean([c[0] for c in curves])),
                    float(np.mean([max(c) for c in curves])),
                    mean_ci([float(c[-1]) for c in curves]),
                )
            )
    return out


def above(a: MeanCI, b: MeanCI) -> bool:
    """``a``'s interval lies wholly above ``b``'s: the two groups separate (an undefined
    interval, one seed, separates from nothing)."""
    ia, ib = a.interval, b.interval
    return ia is not None and ib is not None and ia[0] > ib[1]


def separations(groups: Sequence[tuple[str, MeanCI]]) -> list[tuple[str, str]]:
    """The ordered pairs ``(a, b)`` of groups whose intervals separate, ``a`` above ``b``, in
    the order of ``groups`` (best first)."""
    return [(a, b) for a, sa in groups for b, sb in groups if a != b and above(sa, sb)]


def progress_scores(tournaments: Sequence[Any]) -> dict[str, MeanCI]:
    """Pair of teams (``predator vs prey``) -> the mean and interval of the runs' progress
    scores (``TournamentResult``), NaN scores left out."""
    pairs: dict[str, list[float]] = {}
    for t in tournaments:
        for m in t.matrices:
            if not math.isnan(m.progress):
                pairs.setdefault(" vs ".join(m.teams), []).append(float(m.progress))
    return {p: mean_ci(v) for p, v in pairs.items() if v}


def cost(seconds: Sequence[float]) -> MeanCI | None:
    """The mean training seconds of a run (``RunRecord.seconds``) and their interval."""
    vals = [float(s) for s in seconds if s > 0]
    return mean_ci(vals) if vals else None
