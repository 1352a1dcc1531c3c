"""Figures of a run, written as PNG files (matplotlib's Agg canvas; no window, no pyplot state).

- training curves from ``metrics.csv`` (win rate, mean reward, mean episode length, and Elo
  when the trainer logs an ``elo`` column), mean +- std over the seeds of each sampler;
- a sweep's curves per group (win rate, mean episode length): one figure per metric, a line
  and a +- std band per group;
- tournament heatmaps of the win rate and of the mean episode length (team A, the
  predators, on the x-axis, as in the thesis);
- sampling-frequency heatmaps from the ``picks`` table (opponent version x round, the
  thesis figures 3.3 to 3.8);
- ratings (Elo of each version over training, Nash and alpha-rank mass);
- the trajectories of one episode (2D, or 3D for envs that say ``trajectory_dims = 3``).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from spwrap.evaluation.gauntlet import GauntletCurve
from spwrap.evaluation.tournament import TournamentMatrix, short_label
from spwrap.storage.metrics import read_metrics
from spwrap.storage.store import RunStore

CURVES = (
    ("win_rate", "win rate"),
    ("mean_reward", "mean reward"),
    ("mean_ep_length", "mean episode length"),
    ("elo", "online Elo"),
)


def _save(fig: Figure, path: Path) -> Path:
    """Write ``fig`` to ``path`` atomically: into a temporary file beside it (same suffix,
    so the same format), then renamed into place; a reader never sees half a figure."""
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix}")
    try:
        fig.savefig(tmp, dpi=90)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def curve_stats(
    runs: Sequence[list[dict[str, Any]]], team: str, key: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rounds, mean, std) of ``key`` for ``team`` over runs (populations averaged first)."""
    per_run: list[dict[int, float]] = []
    for rows in runs:
        by_round: dict[int, list[float]] = {}
        for r in rows:
            if r.get("team") == team and isinstance(r.get(key), float) and not np.isnan(r[key]):
                by_round.setdefault(int(r["round"]), []).append(r[key])
        per_run.append({k: float(np.mean(v)) for k, v in by_round.items()})
    rounds = sorted(set().union(*[set(d) for d in per_run])) if per_run else []
    mean, std = [], []
    for rd in rounds:
        vals = [d[rd] for d in per_run if rd in d and not np.isnan(d[rd])]
        mean.append(np.mean(vals) if vals else np.nan)
        std.append(np.std(vals) if vals else np.nan)
    return np.array(rounds), np.array(mean), np.array(std)


def _has_values(data: Sequence[list[dict[str, Any]]], key: str) -> bool:
    return any(
        isinstance(r.get(key), float) and not np.isnan(r[key]) for rows in data for r in rows
    )


def curve_keys(run_dirs: Sequence[Path]) -> list[str]:
    """The :data:`CURVES` that :func:`training_curves` draws for these runs: each one a
    ``metrics.csv`` has a number of (one panel each, in this order)."""
    data = [read_metrics(d) for d in run_dirs]
    return [k for k, _ in CURVES if _has_values(data, k)]


def training_curves(
    run_dirs: Sequence[Path], path: Path, groups: Sequence[str] | None = None
) -> Path | None:
    """Curves of every team; with several runs, mean +- std over the runs of each group
    (``groups[i]`` names run i's group, e.g. its sampler). None when no run has metrics."""
    data = [read_metrics(d) for d in run_dirs]
    if not any(data):
        return None
    groups = list(groups) if groups is not None else ["" for _ in run_dirs]
    keys = [(k, t) for k, t in CURVES if _has_values(data, k)]
    if not keys:  # rows, but not one number in them (no phase finished an episode)
        return None
    teams = list(dict.fromkeys(r["team"] for rows in data for r in rows))
    fig = Figure(figsize=(4.2 * len(keys), 3.4))
    axes = fig.subplots(1, len(keys), squeeze=False)[0]
    for ax, (key, title) in zip(axes, keys):
        for g in dict.fromkeys(groups):
            sel = [rows for rows, gg in zip(data, groups) if gg == g]
            for team in teams:
                x, m, s = curve_stats(sel, team, key)
                if not len(x):
                    continue
                label = (
                    f"{team} ({g}, {len(sel)} runs)"
                    if g and len(sel) > 1
                    else (f"{team} ({g})" if g else team)
                )
                (line,) = ax.plot(x, m, marker="o", ms=3, label=label)
                if len(sel) > 1:
                    ax.fill_between(x, m - s, m + s, alpha=0.2, color=line.get_color())
        ax.set_title(title)
        ax.set_xlabel("round")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


#: The curves of a sweep report: one figure each, one axis per team, one line per group.
GROUP_CURVES = (("win_rate", "win rate"), ("mean_ep_length", "mean episode length"))


def group_curves(
    run_dirs: Sequence[Path],
    groups: Sequence[str],
    folder: Path,
    metrics: Sequence[tuple[str, str]] = GROUP_CURVES,
    prefix: str = "sweep",
) -> list[Path]:
    """One figure per metric (``folder/<prefix>_<metric>.png``), one axis per team, and in it
    per group (``groups[i]`` names run i's group) the mean over its runs (seeds) per round
    with a band of +- one standard deviation (no band for a group of one run). Metrics
    that no ``metrics.csv`` has are skipped; [] when no run has metrics."""
    data = [read_metrics(d) for d in run_dirs]
    if not any(data):
        return []
    teams = list(dict.fromkeys(r["team"] for rows in data for r in rows))
    paths = []
    for key, title in metrics:
        if not any(key in r for rows in data for r in rows):
            continue
        fig = Figure(figsize=(4.6 * len(teams), 3.6))
        axes = fig.subplots(1, len(teams), squeeze=False)[0]
        for ax, team in zip(axes, teams):
            for g in dict.fromkeys(groups):
                sel = [rows for rows, gg in zip(data, groups) if gg == g]
                x, m, s = curve_stats(sel, team, key)
                if not len(x):
                    continue
                (line,) = ax.plot(x, m, marker="o", ms=3, label=f"{g} (n={len(sel)})")
                if len(sel) > 1:
                    ax.fill_between(x, m - s, m + s, alpha=0.2, color=line.get_color())
            ax.set_title(f"{team}: {title}", fontsize=9)
            ax.set_xlabel("round")
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7)
        fig.suptitle(f"{title} per group, mean +- std over seeds", fontsize=10)
        fig.tight_layout()
        paths.append(_save(fig, Path(folder) / f"{prefix}_{key}.png"))
    return paths


def _heatmap(
    ax: Any,
    data: np.ndarray,
    xlabels: list[str],
    ylabels: list[str],
    cmap: str,
    vmin: float | None,
    vmax: float | None,
    fmt: str,
    origin: str = "lower",
) -> Any:
    im = ax.imshow(data, origin=origin, cmap=cmap, vmin=vmin, vmax=vmax, aspect="auto")
    ax.set_xticks(range(len(xlabels)), xlabels, rotation=60, fontsize=7)
    ax.set_yticks(range(len(ylabels)), ylabels, fontsize=7)
    if data.size <= 400:
        for (y, x), v in np.ndenumerate(data):
            if not np.isnan(v):
                r, g, b, _ = im.cmap(im.norm(v))
                dark = 0.299 * r + 0.587 * g + 0.114 * b < 0.5
                ax.text(
                    x,
                    y,
                    format(v, fmt),
                    ha="center",
                    va="center",
                    fontsize=6,
                    color="white" if dark else "black",
                )
    return im


#: What :func:`_heatmap` draws: data, x and y tick labels, colour map, its range, cell format.
_HeatmapData = tuple[np.ndarray, list[str], list[str], str, float | None, float | None, str]


def _heatmap_figure(
    size: tuple[float, float],
    heatmap: _HeatmapData,
    labels: tuple[str, str, str],
    colorbar: str = "",
    origin: str = "lower",
) -> Figure:
    """A figure of ``size`` inches holding one annotated :func:`_heatmap` with its colour bar
    (labelled ``colorbar``) and ``labels``: the x-axis, the y-axis and the title."""
    fig = Figure(figsize=size)
    ax = fig.subplots()
    im = _heatmap(ax, *heatmap, origin=origin)
    fig.colorbar(im, ax=ax, label=colorbar)
    xlabel, ylabel, title = labels
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def tournament_heatmaps(m: TournamentMatrix, folder: Path) -> list[Path]:
    """Heatmaps of team A's win rate (a draw is no win) and of the mean episode length, team
    A on the x-axis, team B's versions top-down in training order as in the tournament's
    table."""
    ta, tb = m.teams
    xl, yl = [short_label(p) for p in m.a], [short_label(p) for p in m.b]
    paths = []
    size = (max(4.5, 0.45 * len(xl) + 2.5), max(3.8, 0.4 * len(yl) + 2))
    for name, data, title, cmap, vmin, vmax, fmt in (
        ("win_rate", m.win_a.T, f"{ta} win rate (a draw is no win)", "RdBu_r", 0.0, 1.0, ".2f"),
        ("episode_length", m.length.T, "mean episode length", "viridis", None, None, ".0f"),
    ):
        fig = _heatmap_figure(
            size,
            (data, xl, yl, cmap, vmin, vmax, fmt),
            (f"{ta} version", f"{tb} version", f"{title}  ({m.episodes} episodes a cell)"),
            origin="upper",
        )
        paths.append(_save(fig, folder / f"tournament_{ta}_vs_{tb}_{name}.png"))
    return paths


def sampling_frequencies(
    store: RunStore,
) -> dict[tuple[str, str], tuple[np.ndarray, list[str], list[int]]]:
    """From the ``picks`` table: for each (learner team, opponent team), the share of picks
    of each opponent version (rows, training order) in each round (columns)."""
    versions = {v.id: v for v in store.versions()}
    rows = store.pick_counts()
    out = {}
    for team, opp in sorted({(r.team, r.opponent_team) for r in rows}):
        sel = [r for r in rows if r.team == team and r.opponent_team == opp]
        vids = sorted(
            {r.opponent_version for r in sel},
            key=lambda v: (
                (versions[v].round, versions[v].idx, versions[v].population)
                if v in versions
                else (10**9, 0, 0)
            ),
        )
        rounds = sorted({r.round for r in sel})
        mat = np.zeros((len(vids), len(rounds)))
        for r in sel:
            mat[vids.index(r.opponent_version), rounds.index(r.round)] += r.n
        mat /= np.maximum(mat.sum(axis=0, keepdims=True), 1)
        out[(team, opp)] = (mat, vids, rounds)
    return out


def sampling_heatmaps(store: RunStore, folder: Path) -> list[Path]:
    """One heatmap per (learner, opponent team): opponent version x round."""
    paths = []
    for (team, opp), (mat, vids, rounds) in sampling_frequencies(store).items():
        pops = {v.rsplit("-", 2)[-2] for v in vids if v.count("-") >= 2}
        labels = [
            v.rsplit("-", 1)[-1] if len(pops) <= 1 else "-".join(v.rsplit("-", 2)[-2:])
            for v in vids
        ]
        fig = _heatmap_figure(
            (max(4.5, 0.3 * len(rounds) + 3), max(3.5, 0.2 * len(vids) + 2)),
            (mat, [str(r) for r in rounds], labels, "magma", 0.0, None, ".2f"),
            (f"round ({team} training)", f"{opp} version picked", f"opponents sampled for {team}"),
            colorbar="share of picks",
        )
        paths.append(_save(fig, folder / f"sampling_{team}_vs_{opp}.png"))
    return paths


def ratings_plot(
    elo: Mapping[str, float],
    order: Mapping[str, list[str]],
    mass: Mapping[str, Mapping[str, float]],
    path: Path,
) -> Path | None:
    """Elo of each version in training order per team, and the Nash / alpha-rank mass.

    Args:
        elo: version id -> Elo over all stored matches.
        order: line label (a team, or a team's population) -> version ids in training order.
        mass: method name -> version id -> probability mass (versions not listed: none).
    """
    if not elo:
        return None
    fig = Figure(figsize=(10, 3.6))
    ax1, ax2 = fig.subplots(1, 2)
    for team, vids in order.items():
        xs = [i for i, v in enumerate(vids) if v in elo]
        ax1.plot(xs, [elo[vids[i]] for i in xs], marker="o", ms=3, label=team)
    ax1.set_xlabel("version index (training order)")
    ax1.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax1.set_title("Elo over all stored matches")
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=7)
    vids = [v for vs in order.values() for v in vs if any(v in m for m in mass.values())]
    width = 0.8 / max(1, len(mass))
    for k, (name, m) in enumerate(mass.items()):
        ax2.bar(np.arange(len(vids)) + k * width, [m.get(v, 0.0) for v in vids], width, label=name)
    ax2.set_xticks(
        np.arange(len(vids)) + 0.4 - width / 2,
        [v.split("-")[0][:4] + v.rsplit("-", 1)[-1] for v in vids],
        rotation=70,
        fontsize=6,
    )
    ax2.set_title("equilibrium mass of tournament versions")
    ax2.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def trajectory_plot(
    traj: Mapping[str, np.ndarray],
    teams: Mapping[str, list[str]],
    path: Path,
    dims: int = 2,
    title: str = "",
    bounds: Sequence[tuple[float, float]] | None = None,
) -> Path | None:
    """Paths of every agent in one episode, inside the env's walls when ``bounds`` gives
    them (``(low, high)`` per axis; drawn in 2D); None when the arrays are not positions."""
    arrays = {a: np.asarray(x, dtype=np.float64) for a, x in traj.items()}
    if not arrays or any(x.ndim != 2 or x.shape[1] < dims or len(x) == 0 for x in arrays.values()):
        return None
    fig = Figure(figsize=(5.5, 5))
    ax = fig.add_subplot(projection="3d" if dims == 3 else None)
    team_of = {a: t for t, ags in teams.items() for a in ags}
    colors = {t: f"C{i}" for i, t in enumerate(teams)}
    for agent, x in arrays.items():
        c = colors.get(team_of.get(agent, ""), "k")
        cols = [x[:, d] for d in range(dims)]
        ax.plot(*cols, color=c, lw=1.2, label=f"{agent}")
        for at, marker, size in ((0, "o", 25), (-1, "x", 40)):
            ax.scatter(*[[v[at]] for v in cols], color=c, marker=marker, s=size)  # type: ignore[misc]
    if dims == 2 and bounds is not None and len(bounds) >= 2:
        from matplotlib.patches import Rectangle

        (x0, x1), (y0, y1) = bounds[0], bounds[1]
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ec="0.2", lw=2.5))
        pad = 0.03 * max(x1 - x0, y1 - y0)
        ax.set_xlim(x0 - pad, x1 + pad)
        ax.set_ylim(y0 - pad, y1 + pad)
        ax.set_aspect("equal")
    elif dims == 2:
        ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(title or "trajectories (o start, x end)", fontsize=9)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def gauntlet_plots(curves: Sequence[GauntletCurve], folder: Path) -> list[Path]:
    """One figure per team, ``gauntlet_<team>.png``: its win rate against each reference
    over training (x: the picked versions in training order)."""
    paths = []
    for c in curves:
        fig = Figure(figsize=(max(5.0, 0.35 * len(c.versions) + 3), 3.6))
        ax = fig.subplots()
        x = np.arange(len(c.versions))
        for ref in c.references:
            ax.plot(x, c.win[ref], marker="o", ms=3, lw=1.4, label=f"vs {ref}")
        ax.set_ylim(-0.03, 1.03)
        ax.set_xticks(x, [short_label(p) for p in c.versions], rotation=60, fontsize=7)
        ax.set_xlabel(f"{c.team} version (training order)")
        ax.set_ylabel("win rate")
        ax.set_title(f"gauntlet: {c.team} against fixed references", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        paths.append(_save(fig, Path(folder) / f"gauntlet_{c.team}.png"))
    return paths
