"""The crosstest of a sweep, grouped by its swept keys: which setting is better, and by how
much, over seeds?

A sweep (:mod:`spwrap.sweep.spec`) is a grid of ordinary runs. :func:`grouped_crosstest`
crosstests every finished run of it (:mod:`.crosstest`; matches cached per run as always),
then groups the runs by the values of the swept keys other than ``seed`` (one group per
sampler in a ``sampler x seed`` grid):

- each run's **score** is its mean total gain against every other run of the sweep (the
  crosstest's run score), and its score per team the mean of that team's gains;
- each group's **mean gain** is the mean of its runs' scores, with a 95% confidence interval
  over seeds: ``mean +- t(0.975, n - 1) * sd / sqrt(n)`` (Student t, ``sd`` the sample
  standard deviation of the n scores; :func:`~.stats.mean_ci`). With one run (n = 1) the
  interval is undefined and shown as such;
- the groups are ranked by their mean gain, best first; ``vs[g][h]`` is the mean total gain
  of g's runs against h's runs.

A grid with no key other than ``seed`` is one group (``all``); a grid without ``seed`` has
one run per group (n = 1). Runs of the sweep that are missing or not finished (``run.db``
meta ``status`` is not ``complete``) are left out with a one-line note each, unless fewer
than two runs remain (one-line :class:`~spwrap.errors.RunStateError`).

Example:
    >>> res = grouped_crosstest("sweeps/samplers", ["episodes=3"])  # doctest: +SKIP
    >>> [(g.label, g.gain.mean, g.gain.interval) for g in res.groups]  # doctest: +SKIP
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from spwrap.errors import RunStateError, reading_runs
from spwrap.evaluation.crosstest import CrosstestResult, run_crosstest
from spwrap.evaluation.engine.evalrun import EvalRun
from spwrap.evaluation.options import CrosstestOptions, parse_options
from spwrap.evaluation.stats import MeanCI, mean_ci
from spwrap.storage.archive import atomic_write
from spwrap.storage.store import RunStore
from spwrap.sweep.spec import SWEEP_FILE, Sweep, SweepRun, load_sweep

__all__ = [
    "GroupStats",
    "GroupedCrosstest",
    "grouped_crosstest",
    "rich_grouped_tables",
]

#: The swept key that tells seeds of one setting apart (never a group key).
SEED_KEY = "seed"
#: The file :func:`grouped_crosstest` writes into the sweep directory.
RESULT_FILE = "crosstest.json"
#: The label of the one group of a grid that sweeps only the seed.
ALL = "all"

Progress = Callable[[int, int], None]


@dataclass
class GroupStats:
    """One group of runs (one setting of the swept keys other than ``seed``)."""

    label: str
    values: dict[str, Any]
    runs: list[str]
    gain: MeanCI
    team_gains: dict[str, MeanCI]
    rank: int = 0

    def as_dict(self) -> dict[str, Any]:
        return {
            "rank": self.rank,
            "label": self.label,
            "values": self.values,
            "runs": self.runs,
            "n": len(self.runs),
            "gain": self.gain.as_dict(),
            "team_gains": {t: s.as_dict() for t, s in self.team_gains.items()},
        }


@dataclass
class GroupedCrosstest:
    """A sweep's crosstest and its groups, ranked best first (``groups``)."""

    sweep: Sweep
    group_keys: list[str]
    groups: list[GroupStats]
    run_group: dict[str, str]
    run_scores: dict[str, float]
    run_team_scores: dict[str, dict[str, float]]
    vs: dict[str, dict[str, float]]
    crosstest: CrosstestResult
    left_out: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    path: Path | None = None

    @property
    def teams(self) -> list[str]:
        return self.crosstest.teams

    @property
    def ranking(self) -> list[tuple[str, float]]:
        """(group label, mean gain), best first."""
        return [(g.label, g.gain.mean) for g in self.groups]

    def group(self, label: str) -> GroupStats:
        return next(g for g in self.groups if g.label == label)

    def as_dict(self) -> dict[str, Any]:
        return {
            "sweep": str(self.sweep.dir),
            "grid": self.sweep.grid,
            "group_keys": self.group_keys,
            "teams": self.teams,
            "options": self.crosstest.options,
            "groups": [g.as_dict() for g in self.groups],
            "ranking": self.ranking,
            "vs": self.vs,
            "runs": [
                {
                    "name": n,
                    "group": self.run_group[n],
                    "score": self.run_scores[n],
                    "team_scores": self.run_team_scores[n],
                }
                for n in self.run_group
            ],
            "left_out": self.left_out,
            "notes": self.notes,
            "crosstest": self.crosstest.as_dict(),
        }


# --- which runs -------------------------------------------------------------------------
def _as_sweep(sweep: Sweep | str | Path) -> Sweep:
    return sweep if isinstance(sweep, Sweep) else load_sweep(sweep)


def check_inside(sweep: Sweep) -> None:
    """Every run folder of the sweep resolves (symlinks followed) inside the sweep."""
    base = sweep.dir.resolve()
    for r in sweep.runs:
        target = r.dir.resolve()
        if target == base or not target.is_relative_to(base):
            raise RunStateError(
                f"{sweep.dir / SWEEP_FILE}: run {r.name!r} resolves to "
                f"{target}, outside the sweep; a sweep's runs are folders "
                f"inside it"
            )


def run_status(run: SweepRun) -> str | None:
    """Why ``run`` is left out (missing, not finished), or None when it is complete."""
    if not run.dir.is_dir():
        return f"missing (no folder {run.dir})"
    db = run.dir / "run.db"
    if not db.is_file():
        return "not started (no run.db)"
    store = RunStore.reader(db)
    try:
        status = store.meta("status")
    finally:
        store.close()
    if status == "complete":
        return None
    return f"not finished (run.db status {status!r}; continue it with spwrap resume {run.dir})"


def finished_runs(sweep: Sweep) -> tuple[list[SweepRun], list[str]]:
    """The sweep's complete runs and one note per run left out.

    Raises:
        RunStateError: a run folder outside the sweep, or fewer than two complete runs.
    """
    check_inside(sweep)
    keep, notes = [], []
    for r in sweep.runs:
        why = run_status(r)
        if why is None:
            keep.append(r)
        else:
            notes.append(f"left out {r.name}: {why}")
    if len(keep) < 2:
        left = [r.name for r in sweep.runs if r not in keep]
        shown = ", ".join(left[:3]) + (f" and {len(left) - 3} more" if len(left) > 3 else "")
        raise RunStateError(
            f"sweep {sweep.dir}: {len(keep)} of {len(sweep.runs)} runs finished, a grouped "
            f"crosstest needs at least 2" + (f" (not finished or missing: {shown})" if left else "")
        )
    return keep, notes


@contextmanager
def open_runs(
    runs: Sequence[SweepRun], registry: Any = None, env: Mapping[str, Any] | None = None
) -> Iterator[list[EvalRun]]:
    """The runs opened for evaluation (reader mode, evaluation's env ``env`` overrides and
    defaults), closed on exit."""
    with ExitStack() as stack:
        yield [
            stack.enter_context(EvalRun(r.dir, registry, env, defaults=True)).require_versions()
            for r in runs
        ]


# --- the numbers ----------------------------------------------------------------------------
def _value_text(v: Any) -> str:
    """A grid value as the label shows it: ``uniform``, ``3``, and a plugin with
    parameters as ``delta_uniform(delta=3)``."""
    if isinstance(v, str):
        return v
    if isinstance(v, Mapping) and isinstance(v.get("name"), str):
        params = ", ".join(f"{k}={_value_text(x)}" for k, x in v.items() if k != "name")
        return f"{v['name']}({params})" if params else v["name"]
    if isinstance(v, bool) or v is None:
        return json.dumps(v)
    return json.dumps(v, default=str)


def group_keys(sweep: Sweep) -> list[str]:
    """The swept keys that make a group: every grid key but ``seed``."""
    return [k for k in sweep.keys if k != SEED_KEY]


def group_label(values: Mapping[str, Any], keys: Sequence[str]) -> str:
    """``sampler=uniform`` (``, ``-joined for several keys); ``all`` without keys."""
    if not keys:
        return ALL
    return ", ".join(f"{k}={_value_text(values.get(k))}" for k in keys)


def summarize(
    sweep: Sweep,
    runs: Sequence[SweepRun],
    res: CrosstestResult,
    notes: Sequence[str] = (),
    level: float = 0.95,
) -> GroupedCrosstest:
    """Group a crosstest of ``runs`` (in the same order as its runs) by the swept keys."""
    keys = group_keys(sweep)
    n = len(runs)
    off = ~np.eye(n, dtype=bool)

    def score(m: np.ndarray) -> np.ndarray:  # mean over the other runs j != i
        return np.array([m[i][off[i]].mean() for i in range(n)])

    total = score(res.total)
    per_team = {t: score(g) for t, g in res.team_gains.items()}
    labels = [group_label(r.values, keys) for r in runs]
    order = list(dict.fromkeys(labels))
    groups = []
    for g in order:
        idx = [i for i, lab in enumerate(labels) if lab == g]
        values = {k: runs[idx[0]].values.get(k) for k in keys}
        groups.append(
            GroupStats(
                g,
                values,
                [runs[i].name for i in idx],
                mean_ci(total[idx], level),
                {t: mean_ci(s[idx], level) for t, s in per_team.items()},
            )
        )
    groups.sort(key=lambda s: -s.gain.mean)  # stable: ties keep the grid order
    for k, s in enumerate(groups, 1):
        s.rank = k
    vs: dict[str, dict[str, float]] = {}
    for g in order:
        vs[g] = {}
        for h in order:
            if h != g:
                vals = [
                    res.total[i, j]
                    for i in range(n)
                    for j in range(n)
                    if labels[i] == g and labels[j] == h
                ]
                vs[g][h] = float(np.mean(vals))
    names = [r.name for r in runs]
    left = [r.name for r in sweep.runs if r.name not in names]
    return GroupedCrosstest(
        sweep,
        keys,
        groups,
        dict(zip(names, labels)),
        {nm: float(v) for nm, v in zip(names, total)},
        {nm: {t: float(s[i]) for t, s in per_team.items()} for i, nm in enumerate(names)},
        vs,
        res,
        left,
        list(notes),
    )


def save_grouped(res: GroupedCrosstest) -> Path:
    """Write ``SWEEP/crosstest.json`` and return its path."""
    path = res.sweep.dir / RESULT_FILE
    atomic_write(path, json.dumps(res.as_dict(), indent=1, default=str).encode())
    res.path = path
    return path


def run_grouped_crosstest(
    sweep: Sweep,
    runs: Sequence[SweepRun],
    opened: Sequence[EvalRun],
    opts: CrosstestOptions,
    notes: Sequence[str] = (),
    progress: Progress | None = None,
) -> GroupedCrosstest:
    """The grouped crosstest of opened runs (``opened[i]`` is ``runs[i]``); not saved."""
    return summarize(sweep, runs, run_crosstest(opened, opts, progress), notes)


def grouped_crosstest(
    sweep: Sweep | str | Path,
    options: Sequence[str] | Mapping[str, Any] = (),
    registry: Any = None,
    progress: Progress | None = None,
    finished: tuple[list[SweepRun], list[str]] | None = None,
) -> GroupedCrosstest:
    """Crosstest every finished run of a sweep and group the gains by the swept keys other
    than ``seed``; saved to ``SWEEP/crosstest.json``.

    Args:
        sweep: a :class:`~spwrap.sweep.spec.Sweep` or its directory.
        options: crosstest options, ``episodes=3 search_radius=3 seed=0 deterministic=true
            metric=win n_envs=64``.
        registry: plugins (the process-wide registry by default).
        progress: called with (episodes done, episodes to play).
        finished: the runs to crosstest and the notes of those left out, as
            :func:`finished_runs` gave them (default: read now); a caller that evaluated
            each run first passes its own, so a run that finishes meanwhile (the sweep
            still training) is not in the crosstest without its other evaluations.

    Returns:
        The :class:`GroupedCrosstest`; ``notes`` has one line per run left out.
    """
    sweep = _as_sweep(sweep)
    opts = parse_options(options, CrosstestOptions, "crosstest")
    runs, notes = finished if finished is not None else finished_runs(sweep)
    with reading_runs([r.dir for r in runs]), open_runs(runs, registry, opts.env) as opened:
        res = run_grouped_crosstest(sweep, runs, opened, opts, notes, progress)
        save_grouped(res)
    return res


# --- tables ---------------------------------------------------------------------------------
def group_rows(res: GroupedCrosstest) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the ranked group table (shared by the CLI and the report)."""
    header = ["#", "group", "n", "mean gain", "95% CI", *[f"{t} gain" for t in res.teams]]
    rows = [
        [
            str(g.rank),
            g.label,
            str(len(g.runs)),
            f"{g.gain.mean:+.3f}",
            g.gain.interval_text(),
            *[g.team_gains[t].text() for t in res.teams],
        ]
        for g in res.groups
    ]
    return header, rows


def vs_rows(res: GroupedCrosstest) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the group x group mean total gain (row group against column)."""
    labels = [g.label for g in res.groups]
    return (
        ["group", *labels],
        [[a, *["" if a == b else f"{res.vs[a][b]:+.2f}" for b in labels]] for a in labels],
    )


def rich_grouped_tables(res: GroupedCrosstest) -> list[Any]:
    """The ranked groups (mean gain over seeds, 95% CI, per-team gains) and, with several
    groups, the group x group gains. The notes on runs left out are the first table's
    caption, so printing the tables prints them."""
    from rich.table import Table

    keys = ", ".join(res.group_keys) or "none (one group)"
    header, rows = group_rows(res)
    first = Table(
        title=f"groups of the sweep by {keys}: mean gain over seeds (each run's "
        f"mean total gain against the other runs), 95% Student-t interval",
        caption="\n".join(res.notes) or None,
    )
    for i, h in enumerate(header):
        first.add_column(h, justify="left" if i == 1 else "right")
    for r in rows:
        first.add_row(*r)
    tables = [first]
    if len(res.groups) > 1:
        header, rows = vs_rows(res)
        vs = Table(
            title="mean total gain of the row group's runs against the column group's "
            "(> 0: row is stronger)"
        )
        for i, h in enumerate(header):
            vs.add_column(h, justify="left" if i == 0 else "right")
        for r in rows:
            vs.add_row(*r)
        tables.append(vs)
    return tables
