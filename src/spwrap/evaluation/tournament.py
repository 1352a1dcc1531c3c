"""The master tournament (thesis 3.3.2): every k-th version of each team against every k-th
version of the other team, n episodes a cell.

Versions are picked by their index in training order (index 0 is the untrained initial
version, index i the one saved after the i-th training chunk): ``0, k, 2k, ...`` plus the
last. With populations, a cell pools the matches of every population of one team against
every population of the other at those indices. With more than two teams there is one matrix
per pair of teams, the other teams played by their latest version.

**Progress score.** In the ideal master tournament the version trained later wins every cell
(a triangular matrix). For each cell (A_i, B_j) let the *later* version be the one whose
training ended later: the higher round, and in the same round the team later in
``team_order``; two initial (untrained) versions are not compared. The cell counts 1 when the
later version's performance P (win rate with draws as half, or the length score) is above
0.5, 0.5 when it is exactly 0.5, and 0 below. The progress score is the mean over the
compared cells: 1 for the ideal triangular matrix, 0 when earlier versions always win, about
0.5 when the matrix has no order.

Example:
    >>> res = tournament(["runs/toy"], every=3, episodes=3)  # doctest: +SKIP
    >>> res.matrices[0].progress
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from itertools import combinations, product
from pathlib import Path
from typing import Any

import numpy as np

from spwrap.errors import RunStateError
from spwrap.evaluation.engine.evalrun import EvalRun
from spwrap.evaluation.engine.match_types import MatchResult, MatchSpec, Player
from spwrap.evaluation.measure import MeasureResult, load_result, play_matches
from spwrap.evaluation.options import TournamentOptions
from spwrap.evaluation.scoring import make_scorer


def select_indices(n: int, every: int) -> list[int]:
    """Every ``every``-th of ``n`` indices starting at 0, plus the last.

    Example:
        >>> select_indices(8, 3)
        [0, 3, 6, 7]
    """
    if n <= 0:
        return []
    return sorted(set(range(0, n, every)) | {n - 1})


def progress_score(perf_a: np.ndarray, later_a: np.ndarray) -> float:
    """The progress score of a tournament matrix.

    Args:
        perf_a: ``perf_a[i, j]`` is team A's performance P in [0, 1] in cell (A_i, B_j)
            (team B's is ``1 - P``).
        later_a: ``1`` where A_i was trained after B_j, ``0`` where B_j was trained after
            A_i, ``nan`` where neither (not compared).

    Returns:
        The share of compared cells in which the later version beat the earlier one (ties
        count half); ``nan`` when no cell is compared.
    """
    perf_a = np.asarray(perf_a, dtype=np.float64)
    later_a = np.asarray(later_a, dtype=np.float64)
    mask = ~np.isnan(later_a)
    if not mask.any():
        return float("nan")
    later_perf = np.where(later_a == 1, perf_a, 1.0 - perf_a)[mask]
    wins = np.where(later_perf > 0.5, 1.0, np.where(later_perf == 0.5, 0.5, 0.0))
    return float(wins.mean())


def ideal_matrix(n_a: int, n_b: int, a_first: bool = True) -> np.ndarray:
    """The ideal master tournament of ``n_a`` x ``n_b`` versions saved once per round
    (index 0 untrained): A_i wins against B_j when A_i was trained later (thesis fig. 3.9)."""
    i = np.arange(n_a)[:, None]
    j = np.arange(n_b)[None, :]
    return ((i > j) if a_first else (i >= j)).astype(float)


@dataclass
class TournamentMatrix:
    """One team pair's tournament. Row ``i`` is team A's i-th picked version, column ``j``
    team B's; heatmaps transpose it so that team A (the predators) is on the x-axis."""

    teams: tuple[str, str]
    a: list[Player]
    b: list[Player]
    perf: np.ndarray
    win_a: np.ndarray
    win_b: np.ndarray
    draw: np.ndarray
    length: np.ndarray
    later_a: np.ndarray
    metric: str
    episodes: int

    @property
    def progress(self) -> float:
        return progress_score(self.perf, self.later_a)

    def as_dict(self) -> dict[str, Any]:
        def arr(x: np.ndarray) -> list[Any]:
            return [[None if np.isnan(v) else float(v) for v in row] for row in x]

        return {
            "teams": list(self.teams),
            "metric": self.metric,
            "episodes": self.episodes,
            "a": [p.version for p in self.a],
            "b": [p.version for p in self.b],
            "a_rounds": [p.round for p in self.a],
            "b_rounds": [p.round for p in self.b],
            "perf": arr(self.perf),
            "win_a": arr(self.win_a),
            "win_b": arr(self.win_b),
            "draw": arr(self.draw),
            "mean_length": arr(self.length),
            "later_a": arr(self.later_a),
            "progress": _nan_none(self.progress),
        }


def _nan_none(x: float) -> float | None:
    return None if np.isnan(x) else float(x)


@dataclass
class TournamentResult(MeasureResult):
    """The tournament of one run: a matrix per pair of teams."""

    matrices: list[TournamentMatrix] = field(default_factory=list)
    name = "tournament"

    def measured(self) -> dict[str, Any]:
        return {"matrices": [m.as_dict() for m in self.matrices]}


def _later(a: Player, b: Player, order: list[str]) -> float:
    if a.round < 0 and b.round < 0:
        return float("nan")
    ka = (a.round, order.index(a.team) if a.round >= 0 else -1)
    kb = (b.round, order.index(b.team) if b.round >= 0 else -1)
    return 1.0 if ka > kb else 0.0 if kb > ka else float("nan")


def picked_players(run: EvalRun, team: str, every: int) -> list[list[Player]]:
    """The picked versions of ``team``: for each picked index, one player per population."""
    by_pop: dict[int, list[Player]] = {}
    for v in run.versions(team):
        by_pop.setdefault(v.population, []).append(run.player(v))
    if not by_pop:
        raise RunStateError(f"{run.dir} has no version of team {team!r}: nothing to evaluate")
    n = min(len(vs) for vs in by_pop.values())
    return [[by_pop[p][i] for p in sorted(by_pop)] for i in select_indices(n, every)]


def run_tournament(
    run: EvalRun, opts: TournamentOptions, on_episode: Callable[[int, int], None] | None = None
) -> TournamentResult:
    """Play (or read from the cache) the master tournament of an opened run."""
    teams = run.teams
    scorer = make_scorer(run.env, opts.metric, opts.long_team)
    picks = {t: picked_players(run, t, opts.every) for t in teams}
    latest = {t: run.latest(t) for t in teams}
    pairs = list(combinations(teams, 2))
    specs: list[MatchSpec] = []
    cells: list[tuple[int, int, int, int]] = []  # (pair, i, j, spec index)
    for pi, (ta, tb) in enumerate(pairs):
        for (i, group_a), (j, group_b) in product(enumerate(picks[ta]), enumerate(picks[tb])):
            for pa, pb in product(group_a, group_b):
                others = tuple(latest[t] for t in teams if t not in (ta, tb))
                cells.append((pi, i, j, len(specs)))
                specs.append(
                    MatchSpec((pa, pb, *others), opts.episodes, opts.seed, opts.deterministic)
                )
    matches = play_matches(run, specs, opts, on_episode)
    results = matches.results
    matrices = []
    for pi, (ta, tb) in enumerate(pairs):
        na, nb = len(picks[ta]), len(picks[tb])
        cell_results: dict[tuple[int, int], list[MatchResult]] = {}
        for p, i, j, si in cells:
            if p == pi:
                cell_results.setdefault((i, j), []).append(results[si])
        shape = (na, nb)
        perf, win_a, win_b, draw, length, later = (np.full(shape, np.nan) for _ in range(6))
        for (i, j), rs in cell_results.items():
            perf[i, j] = np.mean([scorer(r, ta) for r in rs])
            win_a[i, j] = np.mean([r.win_rate(ta) for r in rs])
            win_b[i, j] = np.mean([r.win_rate(tb) for r in rs])
            draw[i, j] = np.mean([r.draw_rate() for r in rs])
            length[i, j] = np.mean([r.mean_length() for r in rs])
            later[i, j] = _later(picks[ta][i][0], picks[tb][j][0], teams)
        matrices.append(
            TournamentMatrix(
                (ta, tb),
                [g[0] for g in picks[ta]],
                [g[0] for g in picks[tb]],
                perf,
                win_a,
                win_b,
                draw,
                length,
                later,
                opts.metric,
                opts.episodes,
            )
        )
    options = opts.model_dump() | {"env": run.env.overrides}
    return TournamentResult(
        run.dir,
        matches.played,
        matches.cached,
        matches.env_steps,
        options=options,
        matrices=matrices,
    )


def save_tournament(result: TournamentResult) -> Path:
    """Write the matrices to ``RUN/evaluation/tournament.json`` and return its path."""
    return result.save()


def load_tournament(run_dir: str | Path) -> dict[str, Any] | None:
    """The saved ``RUN/evaluation/tournament.json``, or ``None`` when there is none."""
    return load_result(run_dir, "tournament")


def short_label(p: Player) -> str:
    """``v3 r2`` (population shown only when not 0)."""
    pop = f" p{p.population}" if p.population else ""
    rnd = "init" if p.round < 0 else f"r{p.round}"
    return f"v{p.idx}{pop} {rnd}"


def rich_table(m: TournamentMatrix) -> Any:
    """A rich Table of a matrix: rows team B's versions, columns team A's (as the heatmap)."""
    from rich.table import Table

    ta, tb = m.teams
    table = Table(
        title=f"{ta} {cell_legend(m.metric)} (columns: {ta}, rows: {tb}); "
        f"progress {_fmt(m.progress)}"
    )
    table.add_column(f"{tb} \\ {ta}")
    for p in m.a:
        table.add_column(short_label(p), justify="right")
    for j, pb in enumerate(m.b):
        table.add_row(short_label(pb), *[_fmt(m.perf[i, j]) for i in range(len(m.a))])
    return table


def cell_legend(metric: str) -> str:
    """What a cell of the tournament's table holds: team A's performance P."""
    if metric == "win":
        return "win rate, a draw counted as half a win"
    return "length score (episode length over the step limit; 1 - that for the catching team)"


def _fmt(x: float) -> str:
    return "-" if x is None or np.isnan(x) else f"{x:.2f}"
