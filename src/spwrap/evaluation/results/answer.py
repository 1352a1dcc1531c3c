"""The first paragraph of a results page: the answer its tables give, in words and numbers
made from them (:mod:`.summary`), so it cannot disagree with them.

For each game (a sweep): which groups the crosstest separates (95% intervals disjoint) and
that every other pair is not told apart; the range of the progress scores; the last
versions' absolute level against each scripted bot; the cost of a run. Then, when the page
has stall hypotheses (:mod:`.stall`), which of them lift a team above the baseline against
a bot.
"""

from __future__ import annotations

from collections.abc import Sequence

from spwrap.evaluation.results.evaluate import SweepEvaluation
from spwrap.evaluation.results.stall import Hypothesis
from spwrap.evaluation.results.summary import (
    RATE,
    Level,
    above,
    cost,
    fmt,
    fmt_ci,
    gauntlet_levels,
    progress_scores,
    separations,
)
from spwrap.evaluation.stats import MeanCI

__all__ = ["answer_lines", "env_name", "game_names"]


def env_name(ev: SweepEvaluation) -> str:
    """The pack the sweep's runs play (``arena``)."""
    env = ev.sweep.base.get("env")
    name = env.get("name") if isinstance(env, dict) else env
    return str(name or "?")


def game_names(evs: Sequence[SweepEvaluation]) -> list[str]:
    """What the page calls each sweep: its env, or its folder's name where two sweeps play
    one env."""
    names = [env_name(ev) for ev in evs]
    return names if len(set(names)) == len(names) else [ev.sweep.dir.name for ev in evs]


def _ci(s: MeanCI) -> str:
    return f"{fmt(s.mean)} {fmt_ci(s)}"


def _rate(s: MeanCI) -> str:
    """A win rate's mean and interval, clipped to [0, 1]."""
    return f"{fmt(s.mean)} {fmt_ci(s, RATE)}"


def _groups(n: int) -> str:
    return f"{n} group" if n == 1 else f"{n} groups"


def _crosstest_sentence(ev: SweepEvaluation) -> str:
    g = ev.grouped
    groups = [(s.label, s.gain) for s in g.groups]
    n = len(groups)
    if n < 2:
        return "the crosstest has one group only: there is nothing to tell apart"
    pairs = n * (n - 1) // 2
    prefix = f"{g.group_keys[0]}=" if len(g.group_keys) == 1 else ""
    seps = separations(groups)
    best = g.groups[0]
    lead = (
        f"the crosstest ranks {best.label.removeprefix(prefix)} first (mean gain "
        f"{_ci(best.gain)}) and {g.groups[-1].label.removeprefix(prefix)} last "
        f"({_ci(g.groups[-1].gain)})"
    )
    if not seps:
        return (
            f"{lead}, but no pair of its {n} groups separates: every 95% interval overlaps "
            f"every other, so the crosstest does not tell them apart"
        )
    shown = "; ".join(f"{a.removeprefix(prefix)} above {b.removeprefix(prefix)}" for a, b in seps)
    return (
        f"{lead}; {len(seps)} of its {pairs} pairs of groups separate (95% intervals "
        f"disjoint): {shown}; every other pair overlaps and is not told apart"
    )


def _progress_sentence(ev: SweepEvaluation) -> str | None:
    by_group = {
        label: progress_scores([ev.tournaments[r] for r in runs])
        for label, runs in ev.group_runs().items()
    }
    means = [(s.mean, label) for label, d in by_group.items() for s in d.values()]
    if not means:
        return None
    lo, hi = min(means), max(means)
    return (
        f"the progress score of the master tournament (0.5 no order, 1 every later version "
        f"wins) is from {fmt(lo[0])} ({lo[1]}) to {fmt(hi[0])} ({hi[1]})"
    )


def _levels(ev: SweepEvaluation) -> dict[str, list[Level]]:
    return {
        label: gauntlet_levels([ev.gauntlets[r].as_dict() for r in runs])
        for label, runs in ev.group_runs().items()
    }


def _gauntlet_sentence(ev: SweepEvaluation) -> str | None:
    by_ref: dict[tuple[str, str], list[tuple[float, str, Level]]] = {}
    for label, levels in _levels(ev).items():
        for lv in levels:
            if lv.scripted:
                by_ref.setdefault((lv.team, lv.reference), []).append((lv.last.mean, label, lv))
    if not by_ref:
        return None
    parts = []
    for (team, ref), vals in by_ref.items():
        lo, hi = min(vals, key=lambda v: v[0]), max(vals, key=lambda v: v[0])
        peak = max(v[2].peak for v in vals)
        parts.append(
            f"{team} against {ref} from {fmt(lo[0])} ({lo[1]}) to {_rate(hi[2].last)} "
            f"({hi[1]}), best peak {fmt(peak)}"
        )
    return "the last versions' win rate against the scripted bots: " + "; ".join(parts)


def _minutes(seconds: float) -> str:
    return f"{seconds / 60:.1f} min"


def _cost_sentence(ev: SweepEvaluation) -> str | None:
    per_group = []
    for label, runs in ev.group_runs().items():
        c = cost([ev.records[r].seconds for r in runs])
        if c is not None:
            per_group.append((c.mean, label))
    if not per_group:
        return None
    lo, hi = min(per_group), max(per_group)
    fastest = min(
        (ev.records[m.name].seconds, m.name) for m in ev.members if ev.records[m.name].seconds > 0
    )
    steps = max(ev.records[m.name].steps for m in ev.members)
    return (
        f"a run's training took {_minutes(lo[0])} ({lo[1]}) to {_minutes(hi[0])} ({hi[1]}) "
        f"on average, for up to {steps:,} learner steps (the fastest run: "
        f"{_minutes(fastest[0])}, {fastest[1]})"
    )


def game_line(ev: SweepEvaluation, name: str) -> str:
    """One bullet: the answer on one game (``name``: what the page calls it)."""
    n_groups = len(ev.grouped.groups)
    seeds = max(len(g.runs) for g in ev.grouped.groups)
    head = (
        f"- **{name}** ({len(ev.members)} of {len(ev.sweep.runs)} runs, {_groups(n_groups)}, "
        f"up to {seeds} seeds each): "
    )
    parts = [_crosstest_sentence(ev)]
    parts += [p for p in (_progress_sentence(ev), _gauntlet_sentence(ev), _cost_sentence(ev)) if p]
    return head + " ".join(p[0].upper() + p[1:] + "." for p in parts)


def stall_line(hyps: Sequence[Hypothesis]) -> str | None:
    """One bullet: which stall hypotheses lift a team's last version above the baseline's
    interval against a scripted bot, and which do not."""
    if len(hyps) < 2:
        return None
    base = {(lv.team, lv.reference): lv for lv in hyps[0].levels if lv.scripted}
    lifted: list[str] = []
    not_lifted: list[str] = []
    for h in hyps[1:]:
        for lv in h.levels:
            b = base.get((lv.team, lv.reference))
            if b is None or not lv.scripted:
                continue
            what = (
                f"{h.label}: {lv.team} against {lv.reference} {_rate(lv.last)} "
                f"(baseline {_rate(b.last)})"
            )
            (lifted if above(lv.last, b.last) else not_lifted).append(what)
    out = "- **where learning stalls**: "
    out += ("lifted above the baseline: " + "; ".join(lifted)) if lifted else "no hypothesis "
    out += "lifts a team above the baseline's interval against a bot" if not lifted else ""
    if not_lifted:
        out += "; not told apart from the baseline: " + "; ".join(not_lifted)
    return out + "."


def answer_lines(games: Sequence[SweepEvaluation], hyps: Sequence[Hypothesis]) -> list[str]:
    """The page's first paragraph: a bullet per game, then one for the stall hypotheses."""
    lines = [game_line(ev, name) for ev, name in zip(games, game_names(games))]
    s = stall_line(hyps)
    return lines + ([s] if s else []) + [""]
