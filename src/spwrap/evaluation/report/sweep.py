"""The report of a sweep (``spwrap report SWEEP``): the sweep's grid, the grouped crosstest
(:mod:`.grouped`: mean gain per group over seeds, 95% interval, ranking), training curves
per group (mean +- std over seeds), progress scores per group, the runs and the crosstest of
the runs, then every run's sections (:mod:`.sections`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from spwrap.errors import ConfigError
from spwrap.evaluation import plots
from spwrap.evaluation.engine.evalrun import EvalRun, check_same_env
from spwrap.evaluation.grouped import (
    GroupedCrosstest,
    group_keys,
    group_label,
    group_rows,
    run_grouped_crosstest,
    save_grouped,
    vs_rows,
)
from spwrap.evaluation.options import ReportOptions
from spwrap.evaluation.ratings.elo import RunRatings
from spwrap.evaluation.report.render import Section, to_html, to_markdown
from spwrap.evaluation.report.runs import ReportResult, check_output_folder
from spwrap.evaluation.report.sections import crosstest_section, number_text, run_sections
from spwrap.evaluation.stats import mean_ci
from spwrap.evaluation.tournament import TournamentResult, run_tournament
from spwrap.storage.archive import atomic_write
from spwrap.sweep.spec import Sweep, SweepRun


def _values_text(values: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in values.items())


def _progress_rows(
    groups: Sequence[tuple[str, Sequence[str]]],
    names: list[str],
    tours: Sequence[TournamentResult],
) -> list[list[str]]:
    """Per group (label, its runs) and team pair: the progress scores of its runs, their
    mean, sd and range."""
    by_run = {
        n: {" vs ".join(m.teams): m.progress for m in t.matrices} for n, t in zip(names, tours)
    }
    pairs = list(dict.fromkeys(p for d in by_run.values() for p in d))
    rows = []
    for label, members in groups:
        for pair in pairs:
            vals = [by_run[n].get(pair, float("nan")) for n in members]
            ok = [v for v in vals if not np.isnan(v)]
            if not ok:
                rows.append([label, pair, "0", "-", "-", "-", ", ".join("-" for _ in vals)])
                continue
            st = mean_ci(ok)
            rows.append(
                [
                    label,
                    pair,
                    str(st.n),
                    f"{st.mean:.3f}",
                    number_text(st.sd, ".3f"),
                    f"{min(ok):.3f} .. {max(ok):.3f}",
                    ", ".join(number_text(v, ".2f") for v in vals),
                ]
            )
    return rows


def different_envs(members: Sequence[SweepRun], runs: Sequence[EvalRun]) -> str | None:
    """``None`` when every run was trained on one env (a crosstest can play them), else a
    short note naming the envs (``toy with env.size=5 in a; toy with env.size=6 in b``)."""
    try:
        check_same_env(runs)
        return None
    except ConfigError:
        pass
    params = [r.env.params.model_dump(mode="json") for r in runs]
    differ = sorted({k for p in params for k in p if any(q.get(k) != p.get(k) for q in params)})
    by_env: dict[str, list[str]] = {}
    for m, r, p in zip(members, runs, params):
        shown = ", ".join(f"env.{k}={p.get(k)}" for k in differ)
        label = f"{r.env.pack.name}" + (f" with {shown}" if shown else "")
        by_env.setdefault(label, []).append(m.name)
    return "; ".join(f"{env} in {', '.join(names)}" for env, names in by_env.items())


def _grouped_section(grouped: GroupedCrosstest, saved: Path) -> Section:
    """The grouped crosstest: the ranked groups, group against group, what was played."""
    gc = Section("Grouped crosstest")
    gc.p(
        "A run's score is its mean total gain against every other run of the sweep "
        "(gain_T(i, j) = P(T_i vs others_j) - P(T_i vs others_i), total = sum over teams); "
        "a group's mean gain is the mean of its runs' scores (its seeds), with the 95% "
        "Student-t interval mean +- t(0.975, n-1) * sd / sqrt(n) (undefined for n = 1). "
        "Groups are ranked by mean gain; intervals that overlap do not separate the groups."
    )
    gc.table(*group_rows(grouped))
    if len(grouped.groups) > 1:
        gc.p(
            "Mean total gain of the row group's runs against the column group's runs "
            "(> 0: the row group is stronger)."
        )
        gc.table(*vs_rows(grouped))
    cr = grouped.crosstest
    gc.p(f"{cr.played} episodes played now, {cr.cached} from the cache; saved: {saved}.")
    return gc


def build_sweep_report(
    sweep: Sweep,
    members: Sequence[SweepRun],
    runs: Sequence[EvalRun],
    opts: ReportOptions,
    notes: Sequence[str] = (),
    on_episode: Callable[[int, int], None] | None = None,
) -> ReportResult:
    """Evaluate the finished runs of a sweep (``runs[i]`` opened from ``members[i]``) and
    write ``report.html`` and ``report.md`` (default folder: the sweep) and
    ``SWEEP/crosstest.json``. A sweep over several envs (``env=toy,arena``) has no grouped
    crosstest, as ``spwrap sweep`` has none: the report says why and shows the rest."""
    out = check_output_folder(opts.out) if opts.out else sweep.dir
    # Every match first (a version that cannot be loaded fails here, before any file is
    # written), then the figures and the report.
    tours = [run_tournament(r, opts.as_tournament(), on_episode) for r in runs]
    envs = different_envs(members, runs)
    grouped = None
    if envs is None:
        grouped = run_grouped_crosstest(
            sweep, members, runs, opts.as_crosstest(), notes, on_episode
        )
        saved = save_grouped(grouped)
    names = [m.name for m in members]
    gkeys = group_keys(sweep)
    labels = [group_label(m.values, gkeys) for m in members]
    keys = ", ".join(gkeys)
    sections: list[Section] = []
    figures: list[Path] = []

    sw = Section(f"Sweep {sweep.dir.name}")
    sw.p(
        f"Sweep directory: {sweep.dir}. {len(sweep.runs)} runs in the grid, {len(members)} "
        f"finished and evaluated; runs are grouped by "
        f"{keys or 'nothing (the grid sweeps only the seed): one group of every run'}."
    )
    for note in notes:
        sw.p(note)
    sw.table(
        ["swept key", "values"],
        [
            [k, ", ".join(map(str, v)) if isinstance(v, list) else str(v)]
            for k, v in sweep.grid.items()
        ],
    )
    if sweep.base:
        sw.p("Base config of every run:")
        sw.pre(yaml.safe_dump(sweep.base, sort_keys=False))
    sections.append(sw)

    if grouped is None:
        gc = Section("Grouped crosstest")
        gc.p(
            f"Not computed: the runs were trained on different envs ({envs}), and a "
            f"crosstest plays runs of one env against each other (spwrap sweep skipped it "
            f"too). Each run's tournament, ratings and curves below stand on their own."
        )
        sections.append(gc)
    else:
        sections.append(_grouped_section(grouped, saved))

    cu = Section("Training curves per group")
    paths = plots.group_curves([r.dir for r in runs], labels, out / "figures")
    cu.p(
        "From each run's metrics.csv: mean over the runs (seeds) of each group per round, "
        "with a band of +- one standard deviation."
    )
    titles = dict(plots.GROUP_CURVES)
    for p_ in paths:
        key = p_.stem.removeprefix("sweep_")
        cu.img(p_, f"{titles.get(key, key)} per group, mean +- std over seeds")
    if not paths:
        cu.p("No run has a metrics.csv: no curves.")
    figures += paths
    sections.append(cu)

    groups = [(g, [n for n, lab in zip(names, labels) if lab == g]) for g in dict.fromkeys(labels)]
    if grouped is not None:  # ranked by mean gain
        groups = [(g.label, g.runs) for g in grouped.groups]
    pr = Section("Progress scores per group")
    pr.p(
        f"Each run's master tournament progress score (share of cells won by the version "
        f"trained later; ideal 1; every={opts.every}, {opts.episodes} episodes a cell), "
        f"their mean, standard deviation and range per group."
    )
    pr.table(
        ["group", "teams", "n", "mean", "sd", "range", "runs"],
        _progress_rows(groups, names, tours),
    )
    sections.append(pr)

    rs = Section("Runs")
    rows = []
    for m, lab, tres in zip(members, labels, tours):
        prog = ", ".join(number_text(mx.progress, ".2f") for mx in tres.matrices)
        rel = os.path.relpath(m.dir, out)
        score = "-" if grouped is None else f"{grouped.run_scores[m.name]:+.3f}"
        rows.append([m.name, lab, _values_text(m.values), score, prog, "complete", rel + "/"])
    left = {r.name for r in sweep.runs} - set(names)
    for r in sweep.runs:
        if r.name in left:
            rows.append([r.name, "-", _values_text(r.values), "-", "-", "left out", "-"])
    rs.table(["run", "group", "values", "score", "progress", "status", "folder"], rows)
    rs.p(
        "Each evaluated run has its own sections below (config, curves, tournament, "
        "ratings, sampling, an episode)."
    )
    sections.append(rs)
    cr = None if grouped is None else grouped.crosstest
    played = 0
    if cr is not None:
        sections.append(crosstest_section(cr, by_sampler=False, title="Crosstest of the runs"))
        played = cr.played

    rats: list[RunRatings] = []
    for run, tres in zip(runs, tours):
        secs, rr, figs = run_sections(run, opts, run.name, tres)
        sections += secs
        figures += figs
        rats.append(rr)
        played += tres.played
    title = f"spwrap report: sweep {sweep.dir.name}"
    html_path, md_path = out / "report.html", out / "report.md"
    atomic_write(html_path, to_html(title, sections).encode())
    atomic_write(md_path, to_markdown(title, sections, out).encode())
    return ReportResult(html_path, md_path, figures, tours, rats, cr, played, grouped)
