"""The report of one or several runs: one self-contained HTML file (every figure embedded as a
base64 PNG, no external resource) and a Markdown summary next to it.

Sections: config, training curves, master tournament (heatmaps, progress score), the last
gauntlet (``spwrap gauntlet``: every version against fixed references), ratings
(Elo, OpenSkill, Nash averaging, alpha-rank), opponent sampling, an episode's trajectories,
and the crosstest when several runs are given. Matches come from the cache when they were
played before, so a report after ``spwrap tournament`` plays nothing new.

The report of a sweep (:func:`build_sweep_report`) starts with the sweep: its grid, the
grouped crosstest (:mod:`.grouped`: mean gain per group over seeds, 95% interval, ranking),
training curves per group (mean +- std over seeds), progress scores per group, the runs and
the crosstest of the runs, then every run's sections as above.
"""

from __future__ import annotations

import base64
import html
import json
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from spwrap.errors import ConfigError
from spwrap.evaluation import plots
from spwrap.evaluation.crosstest import CrosstestResult, run_crosstest, save_crosstest
from spwrap.evaluation.evalrun import EvalRun
from spwrap.evaluation.gauntlet import load_gauntlet
from spwrap.evaluation.grouped import (
    GroupedCrosstest,
    group_rows,
    mean_ci,
    run_grouped_crosstest,
    save_grouped,
    vs_rows,
)
from spwrap.evaluation.options import CrosstestOptions, ReportOptions, TournamentOptions
from spwrap.evaluation.play import play_episode
from spwrap.evaluation.ratings import RunRatings, run_ratings
from spwrap.evaluation.tournament import (
    TournamentResult,
    run_tournament,
    save_tournament,
    short_label,
)
from spwrap.storage.archive import atomic_write
from spwrap.sweep_spec import Sweep, SweepRun


@dataclass
class Section:
    title: str
    blocks: list[tuple[str, Any]] = field(default_factory=list)  # ("p"|"pre"|"img"|"table", x)

    def p(self, text: str) -> None:
        self.blocks.append(("p", text))

    def pre(self, text: str) -> None:
        self.blocks.append(("pre", text))

    def img(self, path: Path | None, caption: str) -> None:
        if path is not None:
            self.blocks.append(("img", (path, caption)))

    def table(self, header: list[str], rows: list[list[str]]) -> None:
        self.blocks.append(("table", (header, rows)))


@dataclass
class ReportResult:
    html: Path
    markdown: Path
    figures: list[Path]
    tournaments: list[TournamentResult]
    ratings: list[RunRatings]
    crosstest: CrosstestResult | None
    played: int
    grouped: GroupedCrosstest | None = None  # the report of a sweep


def _f(x: float | None, fmt: str = ".2f") -> str:
    return "-" if x is None or (isinstance(x, float) and np.isnan(x)) else format(x, fmt)


def _tournament_options(opts: ReportOptions) -> TournamentOptions:
    return TournamentOptions(
        **{k: v for k, v in opts.model_dump().items() if k in TournamentOptions.model_fields}
    )


def _run_sections(
    run: EvalRun, opts: ReportOptions, label: str, tres: TournamentResult
) -> tuple[list[Section], RunRatings, list[Path]]:
    figs = run.dir / "figures"
    figures: list[Path] = []
    head = f" ({label})" if label else ""
    cfg = Section(f"Config{head}")
    cfg.p(f"Run directory: {run.dir}")
    cfg.pre((run.dir / "config.yaml").read_text(encoding="utf-8", errors="replace"))

    curves = Section(f"Training curves{head}")
    path = plots.training_curves([run.dir], figs / "curves.png")
    curves.img(path, "win rate, mean reward and mean episode length per round")
    if path is None:
        curves.p("No metrics.csv yet: the run has finished no training phase.")

    save_tournament(tres)
    tour = Section(f"Master tournament{head}")
    k = opts.every
    tour.p(
        f"Versions 0, {k}, {2 * k}, ... plus the last of each team (every={k}), "
        f"{opts.episodes} episodes a cell, deterministic={opts.deterministic}, "
        f"metric={opts.metric}; "
        f"{tres.played} episodes played now, {tres.cached} from the cache."
    )
    for m in tres.matrices:
        ta, tb = m.teams
        tour.p(
            f"{ta} vs {tb}: progress score {_f(m.progress)} (share of cells in which the "
            f"version trained later wins; 1 is the ideal triangular matrix)."
        )
        for p_ in plots.tournament_heatmaps(m, figs):
            figures.append(p_)
            tour.img(p_, p_.stem.replace("_", " "))
        tour.table(
            [f"{tb} \\ {ta}", *[short_label(p) for p in m.a]],
            [
                [short_label(pb), *[_f(m.perf[i, j]) for i in range(len(m.a))]]
                for j, pb in enumerate(m.b)
            ],
        )

    ratings = run_ratings(run, tres.matrices)
    atomic_write(
        run.dir / "evaluation" / "ratings.json", json.dumps(ratings.as_dict(), indent=1).encode()
    )
    rat = Section(f"Ratings{head}")
    rat.p(
        f"Elo (K=16) and OpenSkill (Plackett-Luce) over all {ratings.games} stored games of "
        f"this run; Nash averaging (maximum-entropy equilibrium) and alpha-rank (alpha=10, "
        f"m=50) of the tournament matrix."
    )
    order: dict[str, list[str]] = {}
    for t in run.teams:
        vs = run.versions(t)
        pops = sorted({v.population for v in vs})
        for pop in pops:
            order[t if len(pops) == 1 else f"{t} p{pop}"] = [
                v.id for v in vs if v.population == pop
            ]
    mass: dict[str, dict[str, float]] = {}
    for name, d in ratings.nash.items():
        mass[f"Nash {name}"] = d["mass"]
    for name, ar_d in ratings.alpha_rank.items():
        mass[f"alpha-rank {name}"] = ar_d
    path = plots.ratings_plot(ratings.elo, order, mass, figs / "ratings.png")
    rat.img(path, "Elo per version and equilibrium mass")
    rows = []
    nash_mass = {k: v for d in ratings.nash.values() for k, v in d["mass"].items()}
    nash_skill = {k: v for d in ratings.nash.values() for k, v in d["skill"].items()}
    ar_mass = {k: v for d in ratings.alpha_rank.values() for k, v in d.items()}
    for vid in sorted(ratings.elo, key=lambda v: -ratings.elo[v]):
        os_ = ratings.openskill.get(vid)
        rows.append(
            [
                vid,
                _f(ratings.elo[vid], ".0f"),
                _f(os_.ordinal if os_ else None),
                _f(nash_mass.get(vid)),
                _f(nash_skill.get(vid), "+.3f"),
                _f(ar_mass.get(vid)),
            ]
        )
    rat.table(
        ["version", "Elo", "OpenSkill ordinal", "Nash mass", "Nash average", "alpha-rank"], rows
    )

    gaunt = _gauntlet_section(run, head)
    figures += [p_ for kind, x in gaunt.blocks if kind == "img" for p_ in [x[0]]]

    samp = Section(f"Opponent sampling{head}")
    for p_ in plots.sampling_heatmaps(run.store, figs):
        figures.append(p_)
        samp.img(p_, p_.stem.replace("_", " "))
    if not samp.blocks:
        samp.p("No opponent picks recorded.")

    traj = Section(f"An episode{head}")
    rec = play_episode(run, {}, seed=opts.seed, deterministic=opts.deterministic, render=False)
    traj.p(
        f"Latest versions ({', '.join(p.version for p in rec.players.values())}), seed "
        f"{opts.seed}: winner {rec.winner or 'none (draw)'} after {rec.length} steps."
    )
    path = None
    if rec.trajectory is not None:
        path = plots.trajectory_plot(
            rec.trajectory, run.env.teams, figs / "trajectory.png", rec.trajectory_dims
        )
    if path is None:
        traj.p("The env exposes no trajectory of positions: no trajectory plot.")
    traj.img(path, "trajectories of the episode")
    figures += [p for p in (figs / "curves.png", figs / "ratings.png", path) if p and p.exists()]
    return [cfg, curves, tour, gaunt, rat, samp, traj], ratings, figures


def _gauntlet_section(run: EvalRun, head: str) -> Section:
    """The run's last gauntlet (``RUN/evaluation/gauntlet.json``, from ``spwrap gauntlet``):
    win rate of every picked version against each fixed reference, curves and table."""
    sec = Section(f"Gauntlet{head}")
    saved = load_gauntlet(run.dir)
    if saved is None:
        sec.p(
            f"No gauntlet yet: spwrap gauntlet {run.dir} plays every version against a "
            f"random policy and the pack's scripted bots (forgetting and cycling show there)."
        )
        return sec
    opts = saved.get("options", {})
    last = {t: max(d["rounds"], default=-1) for t, d in saved["teams"].items()}
    now = {t: max((v.round for v in run.versions(t)), default=-1) for t in run.teams}
    behind = [t for t in run.teams if now[t] > last.get(t, -1)]
    sec.p(
        f"From {run.dir / 'evaluation' / 'gauntlet.json'}: every={opts.get('every')}, "
        f"{opts.get('episodes')} episodes a match, deterministic={opts.get('deterministic')}, "
        f"env overrides {opts.get('env') or 'none'}; references: "
        f"{', '.join(opts.get('references', []))}."
        + (
            f" The archive has trained further since ({', '.join(behind)}): run spwrap "
            f"gauntlet {run.dir} again to add the new versions (the old matches come from "
            f"the cache)."
            if behind
            else ""
        )
    )
    for team, d in saved["teams"].items():
        png = run.dir / "figures" / f"gauntlet_{team}.png"
        if png.is_file():
            sec.img(png, f"gauntlet of the {team}: win rate against each reference")
        refs = list(d["references"])
        labels = [f"v{i} {'init' if r < 0 else f'r{r}'}" for i, r in zip(d["idx"], d["rounds"])]
        sec.table(
            [f"{team} version", *[f"vs {r}" for r in refs]],
            [
                [lab, *[_f(d["references"][r]["win_rate"][k]) for r in refs]]
                for k, lab in enumerate(labels)
            ],
        )
    return sec


def _crosstest_section(
    res: CrosstestResult, by_sampler: bool = True, title: str = "Crosstest"
) -> Section:
    s = Section(title)
    s.p(
        "gain_T(i, j) = P(T_i vs others_j) - P(T_i vs others_i), total = sum over teams; "
        "a positive total says the row run's teams are stronger than the column run's. "
        f"{res.played} episodes played now, {res.cached} from the cache."
    )
    s.table(
        ["run", *res.labels],
        [
            [a, *[f"{res.total[i, j]:+.2f}" for j in range(len(res.labels))]]
            for i, a in enumerate(res.labels)
        ],
    )
    index = {lab: i for i, lab in enumerate(res.labels)}
    s.table(
        ["#", "run", "sampler", "score", *[f"best {t}" for t in res.teams]],
        [
            [
                str(k),
                lab,
                res.samplers[index[lab]],
                f"{sc:+.3f}",
                *[res.best[index[lab]][t].version for t in res.teams],
            ]
            for k, (lab, sc) in enumerate(res.ranking, 1)
        ],
    )
    if by_sampler and res.has_seeds:
        s.p("Samplers over seeds: mean and standard deviation of their runs' scores.")
        s.table(
            ["sampler", "runs", "mean", "std"],
            [
                [g, str(d["n"]), f"{d['mean']:+.3f}", f"{d['std']:.3f}"]
                for g, d in sorted(res.groups.items(), key=lambda kv: -kv[1]["mean"])
            ],
        )
    return s


# --- rendering ---------------------------------------------------------------------------
def _html(title: str, sections: list[Section]) -> str:
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'>",
        f"<title>{html.escape(title)}</title><style>",
        "body{font-family:sans-serif;max-width:1150px;margin:1em auto;padding:0 1em;color:#222}",
        "img{max-width:100%;display:block;margin:.5em 0}figure{margin:1em 0}",
        "figcaption{font-size:.85em;color:#555}pre{background:#f5f5f5;padding:.6em;",
        "font-size:.8em;overflow:auto;max-height:22em}table{border-collapse:collapse;",
        "font-size:.85em;margin:.5em 0}td,th{border:1px solid #ccc;padding:2px 6px;",
        "text-align:right}th{background:#eee}h2{border-bottom:1px solid #ddd}",
        "</style></head><body>",
        f"<h1>{html.escape(title)}</h1>",
    ]
    for sec in sections:
        parts.append(f"<h2>{html.escape(sec.title)}</h2>")
        for kind, x in sec.blocks:
            if kind == "p":
                parts.append(f"<p>{html.escape(x)}</p>")
            elif kind == "pre":
                parts.append(f"<pre>{html.escape(x)}</pre>")
            elif kind == "img":
                path, caption = x
                data = base64.b64encode(Path(path).read_bytes()).decode()
                parts.append(
                    f"<figure><img alt='{html.escape(caption)}' "
                    f"src='data:image/png;base64,{data}'>"
                    f"<figcaption>{html.escape(caption)}</figcaption></figure>"
                )
            elif kind == "table":
                header, rows = x
                parts.append(
                    "<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in header) + "</tr>"
                )
                for r in rows:
                    parts.append(
                        "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>"
                    )
                parts.append("</table>")
    parts.append("</body></html>")
    return "\n".join(parts)


def _markdown(title: str, sections: list[Section], base: Path) -> str:
    lines = [f"# {title}", ""]
    for sec in sections:
        lines += [f"## {sec.title}", ""]
        for kind, x in sec.blocks:
            if kind == "p":
                lines += [x, ""]
            elif kind == "pre":
                lines += ["```yaml", x.rstrip(), "```", ""]
            elif kind == "img":
                path, caption = x
                try:
                    rel = Path(path).resolve().relative_to(base.resolve()).as_posix()
                except ValueError:
                    rel = Path(path).resolve().as_posix()
                lines += [f"![{caption}]({rel})", ""]
            elif kind == "table":
                header, rows = x
                lines.append("| " + " | ".join(header) + " |")
                lines.append("|" + "---|" * len(header))
                lines += ["| " + " | ".join(r) + " |" for r in rows]
                lines.append("")
    return "\n".join(lines)


def check_output_folder(path: str | Path, option: str = "out=") -> Path:
    """Check, before any work, that the report's folder can be written: an existing folder,
    or a name whose missing folders can be created (they are, as ``mkdir -p`` would).

    Raises:
        ConfigError: one line saying what is wrong and what would be accepted.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ConfigError(
            f"{option}{p} is a file; out= names a folder for report.html and "
            f"report.md (an existing one or a new one)"
        )
    folder = p.absolute()
    while not folder.exists() and not folder.is_symlink() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        raise ConfigError(
            f"{option}{p}: {folder} is a file, not a folder; choose another "
            f"folder for report.html and report.md"
        )
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ConfigError(
            f"{option}{p}: cannot write in {folder} (permission denied); choose a writable folder"
        )
    return p


def build_report(
    runs: Sequence[EvalRun],
    opts: ReportOptions,
    on_episode: Callable[[int, int], None] | None = None,
) -> ReportResult:
    """Evaluate ``runs`` (playing only uncached matches) and write the report files."""
    out = check_output_folder(opts.out) if opts.out else runs[0].dir
    sections: list[Section] = []
    figures: list[Path] = []
    rats: list[RunRatings] = []
    several = len(runs) > 1
    played = 0
    # Every match first (a version that cannot be loaded fails here, before any file is
    # written), then the figures and the report.
    tours = [run_tournament(r, _tournament_options(opts), on_episode) for r in runs]
    cross = None
    if several:
        copts = CrosstestOptions(
            **{k: v for k, v in opts.model_dump().items() if k in CrosstestOptions.model_fields}
        )
        cross = run_crosstest(runs, copts, on_episode)
        s = Section("Training curves of all runs")
        path = plots.training_curves(
            [r.dir for r in runs],
            out / "figures" / "curves_all.png",
            [r.cfg.sampler.name for r in runs],
        )
        s.p("Mean and standard deviation over the runs (seeds) of each sampler.")
        s.img(path, "training curves, all runs")
        if path:
            figures.append(path)
        sections.append(s)
    for r, tres in zip(runs, tours):
        secs, rr, figs = _run_sections(r, opts, r.name if several else "", tres)
        sections += secs
        figures += figs
        rats.append(rr)
        played += tres.played
    if cross is not None:
        save_crosstest(cross, out)
        played += cross.played
        sections.append(_crosstest_section(cross))
    title = "spwrap report: " + ", ".join(r.name for r in runs)
    html_path, md_path = out / "report.html", out / "report.md"
    atomic_write(html_path, _html(title, sections).encode())
    atomic_write(md_path, _markdown(title, sections, out).encode())
    return ReportResult(html_path, md_path, figures, tours, rats, cross, played)


# --- the report of a sweep ------------------------------------------------------------------
def _crosstest_options(opts: ReportOptions) -> CrosstestOptions:
    return CrosstestOptions(
        **{k: v for k, v in opts.model_dump().items() if k in CrosstestOptions.model_fields}
    )


def _values_text(values: dict[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in values.items())


def _progress_rows(
    grouped: GroupedCrosstest, names: list[str], tours: Sequence[TournamentResult]
) -> list[list[str]]:
    """Per group and team pair: the progress scores of its runs, their mean, sd and range."""
    by_run = {
        n: {" vs ".join(m.teams): m.progress for m in t.matrices} for n, t in zip(names, tours)
    }
    pairs = list(dict.fromkeys(p for d in by_run.values() for p in d))
    rows = []
    for g in grouped.groups:
        for pair in pairs:
            vals = [by_run[n].get(pair, float("nan")) for n in g.runs]
            ok = [v for v in vals if not np.isnan(v)]
            if not ok:
                rows.append([g.label, pair, "0", "-", "-", "-", ", ".join("-" for _ in vals)])
                continue
            st = mean_ci(ok)
            rows.append(
                [
                    g.label,
                    pair,
                    str(st.n),
                    f"{st.mean:.3f}",
                    _f(st.sd, ".3f"),
                    f"{min(ok):.3f} .. {max(ok):.3f}",
                    ", ".join(_f(v, ".2f") for v in vals),
                ]
            )
    return rows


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
    ``SWEEP/crosstest.json``."""
    out = check_output_folder(opts.out) if opts.out else sweep.dir
    # Every match first (a version that cannot be loaded fails here, before any file is
    # written), then the figures and the report.
    tours = [run_tournament(r, _tournament_options(opts), on_episode) for r in runs]
    grouped = run_grouped_crosstest(
        sweep, members, runs, _crosstest_options(opts), notes, on_episode
    )
    saved = save_grouped(grouped)
    names = [m.name for m in members]
    labels = [grouped.run_group[n] for n in names]
    keys = ", ".join(grouped.group_keys)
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
    sections.append(gc)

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

    pr = Section("Progress scores per group")
    pr.p(
        f"Each run's master tournament progress score (share of cells won by the version "
        f"trained later; ideal 1; every={opts.every}, {opts.episodes} episodes a cell), "
        f"their mean, standard deviation and range per group."
    )
    pr.table(
        ["group", "teams", "n", "mean", "sd", "range", "runs"],
        _progress_rows(grouped, names, tours),
    )
    sections.append(pr)

    rs = Section("Runs")
    rows = []
    for m, tres in zip(members, tours):
        prog = ", ".join(_f(mx.progress, ".2f") for mx in tres.matrices)
        rel = os.path.relpath(m.dir, out)
        rows.append(
            [
                m.name,
                grouped.run_group[m.name],
                _values_text(m.values),
                f"{grouped.run_scores[m.name]:+.3f}",
                prog,
                "complete",
                rel + "/",
            ]
        )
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
    sections.append(_crosstest_section(cr, by_sampler=False, title="Crosstest of the runs"))

    played = cr.played
    rats: list[RunRatings] = []
    for run, tres in zip(runs, tours):
        secs, rr, figs = _run_sections(run, opts, run.name, tres)
        sections += secs
        figures += figs
        rats.append(rr)
        played += tres.played
    title = f"spwrap report: sweep {sweep.dir.name}"
    html_path, md_path = out / "report.html", out / "report.md"
    atomic_write(html_path, _html(title, sections).encode())
    atomic_write(md_path, _markdown(title, sections, out).encode())
    return ReportResult(html_path, md_path, figures, tours, rats, cr, played, grouped)
