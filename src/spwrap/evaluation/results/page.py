"""Writing the results page of a sweep (``OUT/results.md``, ``OUT/figures/``) from a
:class:`~.results.SweepEvaluation`; every number on it comes from that evaluation (the
figures: :mod:`.figures`).

Numbers are shown with 3 decimals and intervals as ``[lo, hi]`` (95% Student t over the
seeds of a group, :func:`~.stats.mean_ci`). The page carries no date or timing of its own
making, so regenerating it from the same sweep gives the same text.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from spwrap.evaluation.results.answer import answer_lines, env_name, game_names
from spwrap.evaluation.results.evaluate import SweepEvaluation, machine_info
from spwrap.evaluation.results.figures import (
    gauntlet_figures,
    heatmap_figure,
    late_match_gif,
    showcase_run,
    teams_references,
)
from spwrap.evaluation.results.stall import Hypothesis
from spwrap.evaluation.results.summary import RATE, Level, fmt, fmt_ci, gauntlet_levels
from spwrap.evaluation.stats import mean_ci
from spwrap.storage.archive import atomic_write

__all__ = ["ResultsPage", "fmt", "fmt_ci", "write_results"]


@dataclass
class ResultsPage:
    markdown: Path
    figures: list[Path] = field(default_factory=list)


def _cell(text: Any) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> list[str]:
    out = ["| " + " | ".join(map(_cell, header)) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(map(_cell, r)) + " |" for r in rows]
    return out + [""]


def _opts_text(opts: Mapping[str, Any], keys: Sequence[str]) -> str:
    def text(v: Any) -> str:
        if isinstance(v, bool):
            return str(v).lower()
        return ",".join(map(str, v)) if isinstance(v, list | tuple) else str(v)

    shown = [f"{k}={text(opts[k])}" for k in keys if k in opts and opts[k] is not None]
    env = opts.get("env") or {}
    shown += [f"env.{k}={text(v)}" for k, v in env.items()] or ["no env overrides"]
    return ", ".join(shown)


def _level_cells(lv: Level) -> list[str]:
    """A team's levels against one reference, as the gauntlet and stall tables show them."""
    return [
        lv.team,
        lv.reference,
        fmt(lv.first),
        fmt(lv.peak),
        fmt(lv.last.mean),
        fmt_ci(lv.last, RATE),
    ]


def _gauntlet_rows(ev: SweepEvaluation) -> tuple[list[str], list[list[str]]]:
    header = ["group", "team", "reference", "first", "peak", "last", "last 95% CI"]
    rows = []
    for label, runs in ev.group_runs().items():
        for lv in gauntlet_levels([ev.gauntlets[name].as_dict() for name in runs]):
            rows.append([label, *_level_cells(lv)])
    return header, rows


# --- the page -------------------------------------------------------------------------------
def _progress_rows(ev: SweepEvaluation) -> tuple[list[str], list[list[str]]]:
    header = ["group", "teams", "n", "mean", "95% CI", "runs"]
    rows = []
    for label, runs in ev.group_runs().items():
        pairs: dict[str, list[float]] = {}
        for name in runs:
            for m in ev.tournaments[name].matrices:
                pairs.setdefault(" vs ".join(m.teams), []).append(m.progress)
        for pair, vals in pairs.items():
            ok = [v for v in vals if not math.isnan(v)]
            s = mean_ci(ok) if ok else None
            rows.append(
                [
                    label,
                    pair,
                    str(len(ok)),
                    fmt(s.mean if s else None),
                    fmt_ci(s, RATE) if s else "-",
                    ", ".join(fmt(v) for v in vals),
                ]
            )
    return header, rows


def _time_rows(ev: SweepEvaluation) -> tuple[list[str], list[list[str]]]:
    header = ["run", "group", "phases", "learner steps", "training s", "first to last commit s"]
    rows = []
    for m in ev.members:
        r = ev.records[m.name]
        rows.append(
            [
                m.name,
                ev.grouped.run_group[m.name],
                str(r.phases),
                str(r.steps),
                fmt(r.seconds),
                fmt(r.span),
            ]
        )
    recs = list(ev.records.values())
    spans = [r.span for r in recs if r.span is not None]
    rows.append(
        [
            "**all runs**",
            "",
            str(sum(r.phases for r in recs)),
            str(sum(r.steps for r in recs)),
            fmt(sum(r.seconds for r in recs)),
            fmt(sum(spans)) if spans else "-",
        ]
    )
    return header, rows


def _crosstest_rows(ev: SweepEvaluation) -> tuple[list[str], list[list[str]]]:
    g = ev.grouped
    header = ["rank", "group", "n", "mean gain", "95% CI"]
    for t in g.teams:
        header += [f"{t} gain", f"{t} 95% CI"]
    rows = []
    for s in g.groups:
        row = [str(s.rank), s.label, str(len(s.runs)), fmt(s.gain.mean), fmt_ci(s.gain)]
        for t in g.teams:
            row += [fmt(s.team_gains[t].mean), fmt_ci(s.team_gains[t])]
        rows.append(row)
    return header, rows


def _left_out(ev: SweepEvaluation, most: int = 5) -> list[str]:
    """A line per run left out (missing, not finished), or with more than ``most`` of them
    one line naming them (the reasons are in ``SWEEP/status.json`` and the runs)."""
    if not ev.notes:
        return []
    if len(ev.notes) <= most:
        return [f"- {n}" for n in ev.notes] + [""]
    done = {m.name for m in ev.members}
    left = [r.name for r in ev.sweep.runs if r.name not in done]
    return [
        f"Left out, missing or not finished ({len(left)} runs): {', '.join(left)}.",
        "",
    ]


def _slim_note(ev: SweepEvaluation) -> list[str]:
    """What a slim copy of the sweep can and cannot do, and the command that rebuilds it
    (nothing for a full sweep)."""
    rebuild = sorted({r.rebuild for r in ev.records.values() if r.rebuild is not None})
    if not rebuild:
        return []
    return [
        "The sweep's runs are a slim copy (`scripts/results.py --slim`): each keeps its "
        "run.db with the match cache, config.yaml, metrics.csv and the weights of the "
        "versions this page plays, so the command above plays nothing. A command that "
        "needs another version's weights or a learner checkpoint (`spwrap play`, "
        "`export`, `resume`, `sweep`, an evaluation with other settings) says so in one "
        "line; the full sweep is rebuilt with:",
        "",
        "```bash",
        *rebuild,
        "```",
        "",
    ]


def _rel(path: Path, base: Path) -> str:
    return os.path.relpath(path, base).replace(os.sep, "/")


def _stall_rows(hyps: Sequence[Hypothesis]) -> tuple[list[str], list[list[str]]]:
    header = ["hypothesis", "changed in", "runs", "team", "reference", "first", "peak"]
    header += ["last", "last 95% CI"]
    rows = []
    for h in hyps:
        for lv in h.levels:
            if not lv.scripted:
                continue
            rows.append([h.label, h.kind, f"{len(h.runs)} ({h.source})", *_level_cells(lv)])
    return header, rows


def _stall_section(hyps: Sequence[Hypothesis]) -> list[str]:
    if not hyps:
        return []
    L = ["## Where learning stalls", ""]
    L += [
        "Each hypothesis changes one thing of the baseline group (the same config and "
        "seeds) and is measured as the baseline is, by its gauntlet against the pack's "
        "scripted bots: in training (a sweep of its own: a shaped reward, random starts) "
        "or in evaluation only (the baseline's runs played again against a changed bot). "
        "First, peak and last as in the gauntlet table above; a hypothesis whose last "
        "interval lies above the baseline's lifts that team, an overlapping one is not told "
        "apart from it.",
        "",
    ]
    return L + _table(*_stall_rows(hyps))


def _game_section(
    ev: SweepEvaluation, out: Path, figs: Path, head: str, registry: Any
) -> tuple[list[str], list[Path]]:
    """The sections of one sweep: settings, crosstest, progress, gauntlet, one run's
    tournament and a late match, wall time; ``head`` prefixes their titles."""
    g = ev.grouped
    sweep = ev.sweep
    figs.mkdir(parents=True, exist_ok=True)
    figures = gauntlet_figures(ev, figs)
    shown = showcase_run(ev)
    heat = heatmap_figure(ev, shown, figs)
    gif, gif_line = late_match_gif(ev, shown, figs, registry)
    figures += [heat] + ([gif] if gif else [])

    L: list[str] = [
        f"## {head}Evaluation settings",
        "",
        f"{len(ev.members)} of {len(sweep.runs)} runs of the grid of `{sweep.dir.name}` are "
        f"finished and evaluated; groups are the values of "
        f"{', '.join(g.group_keys) or 'nothing'} (seeds pooled).",
        "",
    ]
    L += _left_out(ev)
    L += _table(
        ["evaluation", "settings"],
        [
            [
                "gauntlet",
                _opts_text(
                    ev.options["gauntlet"],
                    ["every", "episodes", "deterministic", "seed", "metric", "references"],
                ),
            ],
            [
                "tournament",
                _opts_text(
                    ev.options["tournament"], ["every", "episodes", "deterministic", "seed"]
                ),
            ],
            [
                "crosstest",
                _opts_text(
                    ev.options["crosstest"],
                    ["episodes", "search_radius", "deterministic", "seed", "metric"],
                ),
            ],
        ],
    )

    for kind, notes in ev.identical.items():
        if notes:
            name, msg = next(iter(notes.items()))
            L.append(
                f"- Identical episodes, {kind}: {len(notes)} of "
                f"{len(ev.members) if kind != 'crosstest' else 1} evaluations noted that "
                f"every episode of some matches was the same episode (for example {name}: "
                f"{msg})."
            )
    L += ["", f"## {head}Crosstest: gain per group", ""]
    L += [
        "A run's score is its mean total gain against every other run of the sweep "
        "(gain_T(i, j) = P(T_i vs others_j) - P(T_i vs others_i), total over teams; above "
        "zero: stronger than the others). A group's mean gain is the mean of its runs' "
        "scores; the interval is the 95% Student-t interval over its seeds. Groups are "
        "ranked by mean gain; overlapping intervals do not separate two groups.",
        "",
    ]
    L += _table(*_crosstest_rows(ev))
    L += [
        "Ranking: " + "; ".join(f"{s.rank}. {s.label} ({fmt(s.gain.mean)})" for s in g.groups),
        "",
    ]
    if len(g.groups) > 1:
        labels = [s.label for s in g.groups]
        L += ["Mean total gain of the row group's runs against the column group's:", ""]
        L += _table(
            ["group", *labels],
            [[a, *["" if a == b else fmt(g.vs[a][b]) for b in labels]] for a in labels],
        )

    L += [f"## {head}Progress score per group", ""]
    L += [
        "Each run's master tournament progress score: the share of cells in which the "
        "version trained later wins (1 is the ideal triangular matrix, about 0.5 no order); "
        "mean and 95% interval over the group's seeds (Student-t, clipped to [0, 1]).",
        "",
    ]
    L += _table(*_progress_rows(ev))

    L += [f"## {head}Gauntlet: against fixed references", ""]
    L += [
        "Every picked version of each team against references that never change: a "
        "uniformly random policy and the pack's scripted bots. The curves are the mean "
        "over each group's seeds of the win rate of the version trained in each round; "
        "the table gives the initial version (first), the best version of each run "
        "(peak, mean over seeds) and the last version, with its 95% interval over seeds "
        "(Student-t, clipped to [0, 1], the range of a win rate). Peak above last is "
        "forgetting.",
        "",
    ]
    for p in figures[: len(teams_references(ev))]:
        L += [f"![{p.stem.replace('_', ' ')}]({_rel(p, out)})", ""]
    L += _table(*_gauntlet_rows(ev))

    m = ev.tournaments[shown].matrices[0]
    L += [f"## {head}One run's tournament", ""]
    L += [
        f"Run {shown} (the best-scoring run of the best-ranked group): {m.teams[0]} win rate "
        f"of each picked {m.teams[0]} version (x) against each {m.teams[1]} version (y); "
        f"progress score {fmt(m.progress)}.",
        "",
        f"![tournament of {shown}]({_rel(heat, out)})",
        "",
    ]
    L += [f"## {head}A late match", "", gif_line, ""]
    if gif is not None:
        L += [f"![a late match of {shown}]({_rel(gif, out)})", ""]

    L += [f"## {head}Wall time and steps", ""]
    L += [
        "From each run's own records: phases and learner steps (every team and population) "
        "and training seconds from metrics.csv, the time from the first to the last phase "
        "commit from run.db. A population run trains several learners per team, so it has "
        "more learner steps than the other runs.",
        "",
    ]
    L += _table(*_time_rows(ev))
    return L, figures


def write_results(
    games: SweepEvaluation | Sequence[SweepEvaluation],
    out: str | Path,
    command: str,
    discussion: str | None = None,
    registry: Any = None,
    stall: Sequence[Hypothesis] = (),
) -> ResultsPage:
    """Write ``OUT/results.md`` and its figures under ``OUT/figures/``.

    The page opens with the answer its tables give (:func:`~.answer.answer_lines`), then
    the sections of each sweep (titles prefixed with the sweep's env when there are
    several, figures in ``figures/<sweep>/``), the stall hypotheses, the machine, the
    sweeps' configs, the discussion and the command.

    Args:
        games: the sweeps' evaluations (:func:`~.evaluate.evaluate_sweep`), one per game.
        out: the folder of the page (created when missing).
        command: the command line that regenerates the page, shown on it.
        discussion: markdown included verbatim under "Discussion" (already checked).
        registry: plugins, for playing the GIF's episode.
        stall: the baseline and hypotheses of :func:`~.stall.evaluate_stall`.
    """
    evs = [games] if isinstance(games, SweepEvaluation) else list(games)
    out = Path(out)
    figs = out / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    names = list(dict.fromkeys(env_name(ev) for ev in evs))
    keys = list(dict.fromkeys(k for ev in evs for k in ev.grouped.group_keys))
    sweeps = ", ".join(f"`{ev.sweep.dir.name}`" for ev in evs)
    L: list[str] = [
        f"# Results: {', '.join(keys) or 'runs'} compared on {' and '.join(names)}",
        "",
        *answer_lines(evs, stall),
        f"Generated from the sweep{'s' if len(evs) > 1 else ''} {sweeps} by the command at "
        f"the end of this page; every number on it, the paragraph above included, is "
        f"computed from the sweeps' run directories. Do not edit it by hand: regenerate it.",
        "",
    ]
    figures: list[Path] = []
    several = len(evs) > 1
    names = game_names(evs)
    for ev, name in zip(evs, names):
        head = f"{name}: " if several else ""
        lines, made = _game_section(
            ev, out, figs / ev.sweep.dir.name if several else figs, head, registry
        )
        L += lines
        figures += made
    L += _stall_section(stall)
    L += ["## Machine", "", "Where this page was generated (the runs do not record theirs):", ""]
    L += _table(["", ""], [[k, v] for k, v in machine_info().items()])

    for ev, name in zip(evs, names):
        title = "Sweep config" if len(evs) == 1 else f"{name}: sweep config"
        L += [f"## {title}", "", "Base config of every run, then the grid:", "", "```yaml"]
        grid = {"base": ev.sweep.base, "grid": ev.sweep.grid}
        L += yaml.safe_dump(grid, sort_keys=False).splitlines()
        L += ["```", ""]
    if discussion is not None:
        L += ["## Discussion", "", discussion.rstrip(), ""]
    L += ["## Regenerate", "", "```bash", command, "```", ""]
    for ev in evs:
        L += _slim_note(ev)

    md = out / "results.md"
    atomic_write(md, "\n".join(L).encode())
    return ResultsPage(md, figures)
