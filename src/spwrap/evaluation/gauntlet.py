"""The gauntlet: every version of every team against fixed references.

A tournament is relative to the archive: it hides forgetting and cycling (a predator whose
Elo rises while it loses to every late prey). The gauntlet plays every ``every``-th version
of each team (plus the last; with populations, every population's version at that index)
against references that never change: a uniformly random policy and each scripted bot the
env pack ships, playing every other team. Its curves, win rate against each reference over
training, show whether a team really got better at the game, and when it forgot.

The matches go through the cached match engine (:class:`~.runner.MatchRunner`): a second
gauntlet plays nothing it played before, and a longer one only the new versions. Outputs:
``RUN/evaluation/gauntlet.json`` (written atomically), ``RUN/figures/gauntlet_<team>.png``.

Example:
    >>> res = gauntlet("runs/arena", ["every=2", "episodes=10"])  # doctest: +SKIP
    >>> res.curves[0].win["random"]  # win rate of each picked version against random
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from spwrap.evaluation.engine.evalrun import EvalRun
from spwrap.evaluation.engine.match_types import MatchResult, MatchSpec, Player
from spwrap.evaluation.engine.references import resolve_references
from spwrap.evaluation.engine.runner import MatchRunner
from spwrap.evaluation.measure import MeasureResult, load_result, play_matches
from spwrap.evaluation.options import GauntletOptions
from spwrap.evaluation.scoring import make_scorer
from spwrap.evaluation.tournament import picked_players, short_label


@dataclass
class GauntletCurve:
    """One team's gauntlet: for each picked version (training order) and reference, the
    team's win rate, performance P (draws as half, or the length score), draw rate and
    mean episode length; with populations each value is the mean over populations."""

    team: str
    versions: list[Player]
    references: list[str]
    win: dict[str, list[float]]
    perf: dict[str, list[float]]
    draw: dict[str, list[float]]
    length: dict[str, list[float]]

    def as_dict(self) -> dict[str, Any]:
        return {
            "team": self.team,
            "versions": [p.version for p in self.versions],
            "rounds": [p.round for p in self.versions],
            "idx": [p.idx for p in self.versions],
            "references": {
                r: {
                    "win_rate": self.win[r],
                    "perf": self.perf[r],
                    "draw_rate": self.draw[r],
                    "mean_length": self.length[r],
                }
                for r in self.references
            },
        }


@dataclass
class GauntletResult(MeasureResult):
    """The gauntlet of one run: a curve per team."""

    curves: list[GauntletCurve] = field(default_factory=list)
    name = "gauntlet"

    def measured(self) -> dict[str, Any]:
        return {"teams": {c.team: c.as_dict() for c in self.curves}}


def team_references(run: EvalRun, refs: list[str], team: str) -> list[str]:
    """The references ``team`` plays: the random policy and every bot the pack made for
    another team (:meth:`~spwrap.plugins.envpack.EnvPack.scripted_roles`; an unnamed bot plays all)."""
    roles = run.env.pack.scripted_roles(run.env.params)
    return [r for r in refs if roles.get(r, "") != team]


def gauntlet_specs(
    run: EvalRun, opts: GauntletOptions
) -> tuple[list[str], dict[str, list[list[Player]]], list[tuple[str, int, str, MatchSpec]]]:
    """The references, the picked versions of each team (one player per population at each
    picked index) and the matches ``(team, picked index, reference, spec)``: a version of
    the team against the reference playing every other team."""
    refs = resolve_references(opts.references, run.env.pack, run.env.params)
    picks = {t: picked_players(run, t, opts.every) for t in run.teams}
    cells: list[tuple[str, int, str, MatchSpec]] = []
    for team in run.teams:
        for i, group in enumerate(picks[team]):
            for ref in team_references(run, refs, team):
                others = tuple(run.reference_player(u, ref) for u in run.teams if u != team)
                for p in group:
                    spec = MatchSpec((p, *others), opts.episodes, opts.seed, opts.deterministic)
                    cells.append((team, i, ref, spec))
    return refs, picks, cells


def version_gauntlet(
    run: EvalRun, version_id: str, episodes: int
) -> tuple[dict[str, float], list[tuple[str, MatchSpec, list[Any]]], str]:
    """One version of ``run`` against each reference its team plays, with the options of
    ``spwrap gauntlet RUN episodes=<episodes>`` (so the same cache keys); nothing stored.

    Returns:
        reference -> the version's win rate; the new cache rows ``(key, spec, outcomes)``;
        the fingerprint they were keyed with.
    """
    opts = GauntletOptions(episodes=episodes)
    version = run.archive.get(version_id)
    refs = team_references(
        run, resolve_references(opts.references, run.env.pack, run.env.params), version.team
    )
    me = run.player(version)
    specs = [
        MatchSpec(
            (me, *(run.reference_player(u, ref) for u in run.teams if u != version.team)),
            opts.episodes,
            opts.seed,
            opts.deterministic,
        )
        for ref in refs
    ]
    runner = MatchRunner(run.env, min(opts.n_envs, episodes * len(specs)), batched=opts.batched)
    runner.workers = None  # a handful of episodes: here
    results = runner.play(specs, [run], save=False)
    rows = [row[1:] for row in runner.unsaved]
    return (
        {r: res.win_rate(version.team) for r, res in zip(refs, results)},
        rows,
        runner.fingerprint,
    )


def run_gauntlet(
    run: EvalRun,
    opts: GauntletOptions,
    on_episode: Callable[[int, int], None] | None = None,
) -> GauntletResult:
    """Play (or read from the cache) the gauntlet of an opened run."""
    scorer = make_scorer(run.env, opts.metric, opts.long_team)
    refs, picks, cells = gauntlet_specs(run, opts)
    matches = play_matches(run, [s for *_, s in cells], opts, on_episode)
    by_cell: dict[tuple[str, int, str], list[MatchResult]] = {}
    for (team, i, ref, _), res in zip(cells, matches.results):
        by_cell.setdefault((team, i, ref), []).append(res)
    curves = []
    for team in run.teams:
        team_refs = team_references(run, refs, team)

        def series(
            stat: Callable[[MatchResult], float], team: str = team, team_refs: list[str] = team_refs
        ) -> dict[str, Any]:
            n = len(picks[team])
            return {
                r: [float(np.mean([stat(m) for m in by_cell[(team, i, r)]])) for i in range(n)]
                for r in team_refs
            }

        def win(m: MatchResult, team: str = team) -> float:
            return m.win_rate(team)

        def perf(m: MatchResult, team: str = team) -> float:
            return scorer(m, team)

        curves.append(
            GauntletCurve(
                team,
                [g[0] for g in picks[team]],
                team_refs,
                series(win),
                series(perf),
                series(MatchResult.draw_rate),
                series(MatchResult.mean_length),
            )
        )
    options = opts.model_dump() | {"env": run.env.overrides, "references": refs}
    return GauntletResult(
        run.dir, matches.played, matches.cached, matches.env_steps, options=options, curves=curves
    )


def save_gauntlet(result: GauntletResult) -> Path:
    """Write the curves to ``RUN/evaluation/gauntlet.json`` (atomically); return its path."""
    return result.save()


def load_gauntlet(run_dir: str | Path) -> dict[str, Any] | None:
    """The saved ``RUN/evaluation/gauntlet.json``, or ``None`` when there is none."""
    return load_result(run_dir, "gauntlet")


def table_rows(curve: GauntletCurve) -> tuple[list[str], list[list[str]]]:
    """Header and rows of a team's gauntlet: one row per version, one column per reference
    (win rate), as the printed table and the report show it."""
    header = ["version", *[f"vs {r}" for r in curve.references]]
    rows = [
        [short_label(p), *[f"{curve.win[r][i]:.2f}" for r in curve.references]]
        for i, p in enumerate(curve.versions)
    ]
    return header, rows


def rich_tables(result: GauntletResult) -> list[Any]:
    """One rich Table per team: its versions' win rates against each reference."""
    from rich.table import Table

    tables = []
    episodes = result.options.get("episodes")
    for c in result.curves:
        header, rows = table_rows(c)
        table = Table(title=f"{c.team} win rate against the references ({episodes} episodes)")
        table.add_column(header[0])
        for h in header[1:]:
            table.add_column(h, justify="right")
        for row in rows:
            table.add_row(*row)
        tables.append(table)
    return tables
