"""Crosstest (thesis 3.3.3): which training run produced the strongest teams?

1. **Best version.** For each run and team, the candidates are its versions of the last
   ``search_radius`` rounds. Each candidate plays the other runs' recent versions (their last
   ``search_radius`` rounds) of the other team(s); the one with the highest mean performance P
   is the run's best version of that team.
2. **Cross matches.** For every pair of runs (i, j) and every team T, T's best version of run
   i plays the best versions of the other teams of run j (i = j included).
3. **Gains**, the evorobotpy2 ``c-pop1-pop2`` score: with P a normalised performance (win
   rate, draws half, or the length score),

       gain_T(i, j) = P(T_i vs others_j) - P(T_i vs others_i)

   e.g. predator gain = P(pred_i vs prey_j) - P(pred_i vs prey_i), and the total gain is the
   sum over teams. A positive predator gain says run j's prey are weaker than run i's own (run
   i's predator does better against them), a positive prey gain that run j's predators are
   weaker; so ``total(i, j) > 0`` means run i's teams are stronger than run j's.
4. **Ranking**: each run's score is its mean total gain against every other run. Runs that
   share a sampler (``sampler.name`` of their config) are seeds of one method: the ranking of
   methods shows the mean and the standard deviation of its runs' scores.

Example:
    >>> res = crosstest(["runs/uniform-s0", "runs/latest-s0"])  # doctest: +SKIP
    >>> res.ranking
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from spwrap.errors import ConfigError, RunStateError
from spwrap.evaluation.engine.evalrun import EvalRun, check_same_env
from spwrap.evaluation.engine.match_types import MatchResult, MatchSpec, Player
from spwrap.evaluation.engine.runner import MatchRunner
from spwrap.evaluation.options import CrosstestOptions
from spwrap.evaluation.scoring import Scorer, make_scorer, warn_identical
from spwrap.storage.archive import atomic_write


def gains(perf: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Per-team gains and the total gain from ``perf[T][i, j] = P(T_i vs others_j)``.

    Example:
        >>> g, total = gains({"pred": np.array([[.5, .9], [.2, .4]]),
        ...                   "prey": np.array([[.5, .6], [.3, .6]])})
        >>> total.round(2).tolist()
        [[0.0, 0.5], [-0.5, 0.0]]
    """
    per_team = {t: p - np.diag(p)[:, None] for t, p in perf.items()}
    total = np.sum(list(per_team.values()), axis=0)
    return per_team, total


def run_scores(total: np.ndarray) -> np.ndarray:
    """Each run's mean total gain against the other runs."""
    n = len(total)
    if n < 2:
        return np.zeros(n)
    return (total.sum(axis=1) - np.diag(total)) / (n - 1)


def group_summary(
    labels: Sequence[str], groups: Sequence[str], total: np.ndarray
) -> dict[str, dict[str, Any]]:
    """Mean and std of the run scores of each group (sampler) and its gains against the
    other groups."""
    scores = run_scores(total)
    names = list(dict.fromkeys(groups))
    out: dict[str, dict[str, Any]] = {}
    for g in names:
        idx = [i for i, x in enumerate(groups) if x == g]
        vs: dict[str, dict[str, float]] = {}
        for h in names:
            if h == g:
                continue
            jdx = [j for j, x in enumerate(groups) if x == h]
            vals = [total[i, j] for i in idx for j in jdx]
            vs[h] = {"mean": float(np.mean(vals)), "std": float(np.std(vals))}
        out[g] = {
            "runs": [labels[i] for i in idx],
            "n": len(idx),
            "mean": float(np.mean(scores[idx])),
            "std": float(np.std(scores[idx])),
            "vs": vs,
        }
    return out


@dataclass
class CrosstestResult:
    """Best versions, performance, gains and rankings of a crosstest."""

    runs: list[Path]
    labels: list[str]
    samplers: list[str]
    teams: list[str]
    best: list[dict[str, Player]]
    best_scores: list[dict[str, float]]
    perf: dict[str, np.ndarray]
    team_gains: dict[str, np.ndarray]
    total: np.ndarray
    played: int
    cached: int
    options: dict[str, Any]

    @property
    def scores(self) -> np.ndarray:
        return run_scores(self.total)

    @property
    def ranking(self) -> list[tuple[str, float]]:
        """(run label, mean total gain), best first."""
        order = np.argsort(-self.scores, kind="stable")
        return [(self.labels[i], float(self.scores[i])) for i in order]

    @property
    def groups(self) -> dict[str, dict[str, Any]]:
        return group_summary(self.labels, self.samplers, self.total)

    @property
    def has_seeds(self) -> bool:
        return any(g["n"] > 1 for g in self.groups.values())

    def as_dict(self) -> dict[str, Any]:
        return {
            "runs": [str(r) for r in self.runs],
            "labels": self.labels,
            "samplers": self.samplers,
            "teams": self.teams,
            "options": self.options,
            "best": [{t: p.version for t, p in b.items()} for b in self.best],
            "best_scores": self.best_scores,
            "perf": {t: p.tolist() for t, p in self.perf.items()},
            "gains": {t: g.tolist() for t, g in self.team_gains.items()},
            "total": self.total.tolist(),
            "ranking": self.ranking,
            "groups": self.groups,
            "played": self.played,
            "cached": self.cached,
        }


def _recent(run: EvalRun, team: str, radius: int) -> list[Player]:
    vs = run.versions(team)
    if not vs:
        raise RunStateError(f"{run.dir} has no version of team {team!r}")
    last = max(v.round for v in vs)
    return [run.player(v) for v in vs if v.round > last - radius]


def _label(runs: Sequence[EvalRun]) -> list[str]:
    names = [r.name for r in runs]
    if len(set(names)) == len(names):
        return names
    return [str(r.dir) for r in runs]


def run_crosstest(
    runs: Sequence[EvalRun],
    opts: CrosstestOptions,
    on_episode: Callable[[int, int], None] | None = None,
) -> CrosstestResult:
    """Crosstest opened runs (at least two, trained on one env)."""
    if len(runs) < 2:
        raise ConfigError(f"crosstest needs at least two runs, got {len(runs)}")
    dirs = [r.dir for r in runs]
    dup = next((d for d in dirs if dirs.count(d) > 1), None)
    if dup is not None:
        raise ConfigError(f"crosstest: run {dup} is given twice")
    env = check_same_env(runs)
    teams = list(env.teams)
    scorer: Scorer = make_scorer(env, opts.metric, opts.long_team)
    runner = MatchRunner(env, opts.n_envs, batched=opts.batched)
    progress = [0]
    every_result: list[MatchResult] = []

    def play(specs: list[MatchSpec]) -> list[Any]:
        total = sum(s.episodes for s in specs)
        base = progress[0]
        res = runner.play(
            specs,
            runs,
            None if on_episode is None else (lambda n: on_episode(base + n, base + total)),
        )
        progress[0] += total
        every_result.extend(res)
        return res

    recent = [{t: _recent(r, t, opts.search_radius) for t in teams} for r in runs]

    def profiles(j: int, team: str) -> list[dict[str, Player]]:
        """Recent profiles of the teams other than ``team`` in run j (aligned by position)."""
        others = [t for t in teams if t != team]
        n = min(len(recent[j][t]) for t in others)
        return [{t: recent[j][t][-n:][k] for t in others} for k in range(n)]

    def spec(profile: dict[str, Player]) -> MatchSpec:
        return MatchSpec(
            tuple(profile[t] for t in teams), opts.episodes, opts.seed, opts.deterministic
        )

    # 1. best version of each team of each run
    search: list[tuple[int, str, int, MatchSpec]] = []
    for i in range(len(runs)):
        for t in teams:
            for c, cand in enumerate(recent[i][t]):
                for j in range(len(runs)):
                    if j != i:
                        for prof in profiles(j, t):
                            search.append((i, t, c, spec({**prof, t: cand})))
    results = play([s for *_, s in search])
    sums: dict[tuple[int, str, int], list[float]] = {}
    for (i, t, c, _), r in zip(search, results):
        sums.setdefault((i, t, c), []).append(scorer(r, t))
    best: list[dict[str, Player]] = []
    best_scores: list[dict[str, float]] = []
    for i in range(len(runs)):
        b, bs = {}, {}
        for t in teams:
            means = [float(np.mean(sums[(i, t, c)])) for c in range(len(recent[i][t]))]
            c = max(range(len(means)), key=lambda k: (means[k], k))  # ties: the latest
            b[t], bs[t] = recent[i][t][c], means[c]
        best.append(b)
        best_scores.append(bs)
    played = sum(r.played for r in results)
    asked = sum(s.episodes for *_, s in search)

    # 2. cross matches between best versions
    n = len(runs)
    cross: list[tuple[str, int, int, MatchSpec]] = []
    for t in teams:
        for i in range(n):
            for j in range(n):
                cross.append((t, i, j, spec({**{u: best[j][u] for u in teams}, t: best[i][t]})))
    results = play([s for *_, s in cross])
    perf = {t: np.zeros((n, n)) for t in teams}
    for (t, i, j, _), r in zip(cross, results):
        perf[t][i, j] = scorer(r, t)
    played += sum(r.played for r in results)
    asked += sum(s.episodes for *_, s in cross)
    team_gains, total = gains(perf)
    warn_identical(every_result, env, opts.deterministic)
    return CrosstestResult(
        dirs,
        _label(runs),
        [r.cfg.sampler.name for r in runs],
        teams,
        best,
        best_scores,
        perf,
        team_gains,
        total,
        played,
        asked - played,
        opts.model_dump() | {"env": env.overrides},
    )


def save_crosstest(result: CrosstestResult, folder: Path) -> Path:
    path = folder / "evaluation" / "crosstest.json"
    atomic_write(path, json.dumps(result.as_dict(), indent=1).encode())
    return path


def rich_tables(res: CrosstestResult) -> list[Any]:
    """The N x N total gain table and the ranking (of runs, and of samplers over seeds)."""
    from rich.table import Table

    gain = Table(title="total gain (row run against column run; > 0: row is stronger)")
    gain.add_column("run")
    for lab in res.labels:
        gain.add_column(lab, justify="right")
    for i, lab in enumerate(res.labels):
        gain.add_row(lab, *[f"{res.total[i, j]:+.2f}" for j in range(len(res.labels))])
    rank = Table(title="ranking (mean total gain against the other runs)")
    for col in ("#", "run", "sampler", "score", *[f"best {t}" for t in res.teams]):
        rank.add_column(col)
    index = {lab: i for i, lab in enumerate(res.labels)}
    for k, (lab, score) in enumerate(res.ranking, 1):
        i = index[lab]
        rank.add_row(
            str(k),
            lab,
            res.samplers[i],
            f"{score:+.3f}",
            *[res.best[i][t].version for t in res.teams],
        )
    tables = [gain, rank]
    if res.has_seeds:
        by = Table(title="samplers over seeds (mean +- std of the runs' scores)")
        for col in ("sampler", "runs", "mean", "std"):
            by.add_column(col)
        for g, d in sorted(res.groups.items(), key=lambda kv: -kv[1]["mean"]):
            by.add_row(g, str(d["n"]), f"{d['mean']:+.3f}", f"{d['std']:.3f}")
        tables.append(by)
    return tables
