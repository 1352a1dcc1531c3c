"""The sections of one run in a report (:mod:`.report`): config, training curves, master
tournament (heatmaps, progress score), ratings (Elo, OpenSkill, Nash averaging, alpha-rank,
written to ``RUN/evaluation/ratings.json``), the last gauntlet, opponent sampling and an
episode's trajectories; and the crosstest of several runs.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from spwrap.evaluation import plots
from spwrap.evaluation.crosstest import CrosstestResult
from spwrap.evaluation.engine.evalrun import EvalRun
from spwrap.evaluation.gauntlet import load_gauntlet
from spwrap.evaluation.options import ReportOptions
from spwrap.evaluation.play import play_episode
from spwrap.evaluation.ratings.elo import RunRatings, run_ratings
from spwrap.evaluation.report.render import Section
from spwrap.evaluation.tournament import (
    TournamentResult,
    cell_legend,
    save_tournament,
    short_label,
)
from spwrap.storage.archive import atomic_write, pruned_message
from spwrap.storage.wrapper_run import ORIGIN, ORIGIN_KEY


def number_text(x: float | None, spec: str = ".2f") -> str:
    """``x`` formatted by ``spec`` for a report's table or text; ``-`` for none or NaN."""
    return "-" if x is None or (isinstance(x, float) and np.isnan(x)) else format(x, spec)


def run_sections(
    run: EvalRun, opts: ReportOptions, label: str, tres: TournamentResult
) -> tuple[list[Section], RunRatings, list[Path]]:
    """The sections of one run in a report (config, curves, tournament, gauntlet, ratings,
    sampling, an episode), titled with `` (label)`` when given; also its ratings and the
    figures written."""
    figs = run.dir / "figures"
    figures: list[Path] = []
    head = f" ({label})" if label else ""
    cfg = Section(f"Config{head}")
    cfg.p(f"Run directory: {run.dir}")
    cfg.pre((run.dir / "config.yaml").read_text(encoding="utf-8", errors="replace"))
    if run.store.meta(ORIGIN_KEY) == ORIGIN:
        _models(run, cfg)

    curves = Section(f"Training curves{head}")
    path = plots.training_curves([run.dir], figs / "curves.png")
    shown = [title for key, title in plots.CURVES if key in plots.curve_keys([run.dir])]
    curves.img(path, f"{', '.join(shown)} per round and team")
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
            f"{ta} vs {tb}: progress score {number_text(m.progress)} (share of cells in which the "
            f"version trained later wins; 1 is the ideal triangular matrix). The table's cells: "
            f"{ta}'s {cell_legend(m.metric)}; rows {tb}'s versions in training order, top-down "
            f"as in the heatmaps."
        )
        for p_ in plots.tournament_heatmaps(m, figs):
            figures.append(p_)
            tour.img(p_, p_.stem.replace("_", " "))
        tour.table(
            [f"{tb} \\ {ta}", *[short_label(p) for p in m.a]],
            [
                [short_label(pb), *[number_text(m.perf[i, j]) for i in range(len(m.a))]]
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
                number_text(ratings.elo[vid], ".0f"),
                number_text(os_.ordinal if os_ else None),
                number_text(nash_mass.get(vid)),
                number_text(nash_skill.get(vid), "+.3f"),
                number_text(ar_mass.get(vid)),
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
    if not samp.blocks and run.archive.slim is not None:
        samp.p(
            "The opponent picks are not in this slim copy (it keeps no per-episode training "
            f"log); rerun the sweep: {run.archive.slim.command}"
        )
    elif not samp.blocks:
        samp.p("No opponent picks recorded.")

    traj = Section(f"An episode{head}")
    slim = run.archive.slim
    gone = [v for v in (run.latest(t).version for t in run.teams) if slim and v in slim.pruned]
    path = None
    if slim is not None and gone:  # a slim copy without the latest weights plays nothing
        traj.p(f"No episode: {pruned_message(gone[0], run.dir, slim.command)}.")
    else:
        rec = play_episode(run, {}, seed=opts.seed, deterministic=opts.deterministic, render=False)
        traj.p(
            f"Latest versions ({', '.join(p.version for p in rec.players.values())}), seed "
            f"{opts.seed}: winner {rec.winner or 'none (draw)'} after {rec.length} steps."
        )
        if rec.trajectory is not None:
            path = plots.trajectory_plot(
                rec.trajectory,
                run.env.teams,
                figs / "trajectory.png",
                rec.trajectory_dims,
                bounds=rec.trajectory_bounds,
            )
        if path is None:
            traj.p("The env exposes no trajectory of positions: no trajectory plot.")
        traj.img(path, "trajectories of the episode")
    figures += [p for p in (figs / "curves.png", figs / "ratings.png", path) if p and p.exists()]
    return [cfg, curves, tour, gaunt, rat, samp, traj], ratings, figures


def _models(run: EvalRun, sec: Section) -> None:
    """A wrapper's run: the user's models, as recorded with each version (the config holds
    no algorithm): one row per team and run of versions with the same model record."""
    sec.p(
        "Made by SelfPlayWrapper: the config above holds the wrapper's settings only; the "
        "models were the user's own, their algorithm and hyperparameters as SB3 kept them "
        "when each version was added:"
    )
    rows: list[list[str]] = []
    for team in run.teams:
        groups: list[tuple[Any, list[str]]] = []
        for v in run.versions(team):
            rec = v.metrics.get("model")
            if groups and groups[-1][0] == rec:
                groups[-1][1].append(v.id)
            else:
                groups.append((rec, [v.id]))
        for rec, ids in groups:
            span = ids[0] if len(ids) == 1 else f"{ids[0]} .. {ids[-1]} ({len(ids)})"
            if not isinstance(rec, dict):
                rows.append([team, span, "not recorded", "-"])
                continue
            hp = rec.get("hyperparameters") or {}
            text = ", ".join(f"{k}={json.dumps(x)}" for k, x in hp.items())
            algo = f"{str(rec.get('class', '?')).rsplit('.', 1)[-1]} ({rec.get('policy', '?')})"
            rows.append([team, span, algo, text])
    sec.table(["team", "versions", "algorithm (policy)", "hyperparameters"], rows)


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
                [lab, *[number_text(d["references"][r]["win_rate"][k]) for r in refs]]
                for k, lab in enumerate(labels)
            ],
        )
    return sec


def crosstest_section(
    res: CrosstestResult, by_sampler: bool = True, title: str = "Crosstest"
) -> Section:
    """The crosstest of several runs as a report section: the gain matrices and the table."""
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
