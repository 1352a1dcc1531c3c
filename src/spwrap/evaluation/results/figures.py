"""The figures of a sweep's results page (:mod:`.page`): the gauntlet curves of
each team (mean over each group's seeds), one run's tournament heatmap and a small GIF of
that run's latest versions playing an episode."""

from __future__ import annotations

import io
import os
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from spwrap.evaluation import plots
from spwrap.evaluation.engine.evalrun import EvalRun
from spwrap.evaluation.play import play_episode, save_gif
from spwrap.evaluation.results.evaluate import SweepEvaluation
from spwrap.storage.archive import atomic_write

__all__ = [
    "gauntlet_figures",
    "gauntlet_series",
    "heatmap_figure",
    "late_match_gif",
    "short_group",
    "showcase_run",
    "teams_references",
]

#: Size of the GIF of a late match: at most this many frames, this wide (pixels).
GIF_FRAMES = 60
GIF_WIDTH = 200


def _save_png(fig: Any, path: Path) -> Path:
    """Write a matplotlib figure as a PNG, atomically (Agg canvas, no pyplot state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    atomic_write(path, buf.getvalue())
    return path


def gauntlet_series(
    ev: SweepEvaluation, runs: Sequence[str], team: str, ref: str
) -> dict[int, list[float]]:
    """Round -> win rate against ``ref`` of the picked version of each run at that round."""
    by_round: dict[int, list[float]] = {}
    for name in runs:
        d = ev.gauntlets[name].as_dict()["teams"].get(team)
        if d is None or ref not in d["references"]:
            continue
        for rnd, w in zip(d["rounds"], d["references"][ref]["win_rate"]):
            by_round.setdefault(int(rnd), []).append(float(w))
    return by_round


def teams_references(ev: SweepEvaluation) -> list[tuple[str, list[str]]]:
    """Each team and the references its gauntlet played (those of the sweep's first run)."""
    first = ev.gauntlets[ev.members[0].name].as_dict()["teams"]
    return [(t, list(d["references"])) for t, d in first.items()]


def short_group(ev: SweepEvaluation, label: str) -> str:
    """A group's label without ``key=`` when the sweep groups by one key (``uniform``)."""
    keys = ev.grouped.group_keys
    return label.removeprefix(f"{keys[0]}=") if len(keys) == 1 else label


def gauntlet_figures(ev: SweepEvaluation, folder: Path) -> list[Path]:
    """``folder/gauntlet_<team>.png``: one axis per reference, one line per group, the mean
    over the group's seeds of the win rate of each round's version (x: round, init first)."""
    from matplotlib.figure import Figure

    paths = []
    groups = ev.group_runs()
    for team, refs in teams_references(ev):
        ncol = min(4, max(1, len(groups)))
        legend_rows = -(-len(groups) // ncol)
        legend_h = 0.22 * legend_rows + 0.3  # inches under the axes for the legend
        fig = Figure(figsize=(max(4.6 * len(refs), 7.5), 3.6 + legend_h))
        axes = fig.subplots(1, len(refs), squeeze=False)[0]
        for ax, ref in zip(axes, refs):
            for k, (label, runs) in enumerate(groups.items()):
                s = gauntlet_series(ev, runs, team, ref)
                x = sorted(s)
                ax.plot(
                    x,
                    [float(np.mean(s[r])) for r in x],
                    marker="o",
                    ms=3,
                    lw=1.2,
                    color=f"C{k % 10}",
                    ls="-" if k < 10 else "--",
                    label=f"{short_group(ev, label)} (n={len(runs)})",
                )
            ticks = sorted(
                {r for runs in groups.values() for r in gauntlet_series(ev, runs, team, ref)}
            )
            ax.set_xticks(ticks, ["init" if r < 0 else str(r) for r in ticks], fontsize=7)
            ax.set_ylim(-0.03, 1.03)
            ax.set_xlabel(f"{team} version (round trained)")
            ax.set_title(f"{team} vs {ref}", fontsize=9)
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("win rate, mean over seeds")
        handles, labels = axes[0].get_legend_handles_labels()
        fig.legend(  # under the axes, across the figure, at a readable size
            handles,
            labels,
            title=", ".join(ev.grouped.group_keys) or None,
            title_fontsize=9,
            fontsize=9,
            loc="lower center",
            ncol=ncol,
            frameon=False,
        )
        fig.suptitle(f"gauntlet of the {team}: win rate against fixed references", fontsize=10)
        fig.tight_layout(rect=(0.0, legend_h / (3.6 + legend_h), 1.0, 1.0))
        paths.append(_save_png(fig, folder / f"gauntlet_{team}.png"))
    return paths


# --- one run: heatmap and a late match --------------------------------------------------------
def showcase_run(ev: SweepEvaluation) -> str:
    """The run shown alone: the best-scoring run of the best-ranked group."""
    g = ev.grouped.groups[0]
    return max(g.runs, key=lambda n: ev.grouped.run_scores[n])


def heatmap_figure(ev: SweepEvaluation, name: str, folder: Path) -> Path:
    """The win-rate heatmap of the first team pair of run ``name``'s tournament, as
    ``folder/tournament_<run>.png``."""
    m = ev.tournaments[name].matrices[0]
    tmp = folder / f".heatmaps-{os.getpid()}"
    try:
        win = plots.tournament_heatmaps(m, tmp)[0]
        path = folder / f"tournament_{name}.png"
        os.replace(win, path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return path


def late_match_gif(
    ev: SweepEvaluation, name: str, folder: Path, registry: Any = None
) -> tuple[Path | None, str]:
    """A GIF of run ``name``'s latest versions playing one episode (evaluation env, seed 0,
    the tournament's ``deterministic``), thinned and scaled down to stay small; and a line
    saying what it shows. No GIF (None) when the env renders no frames."""
    from PIL import Image

    from spwrap.evaluation.play import RenderError

    topts = ev.options["tournament"]
    run_dir = next(m.dir for m in ev.members if m.name == name)
    with EvalRun(run_dir, registry, topts.get("env") or {}, defaults=True) as run:
        try:
            rec = play_episode(
                run,
                {},
                seed=0,
                deterministic=bool(topts.get("deterministic", True)),
                max_frames=GIF_FRAMES,
            )
        except RenderError as exc:
            return None, f"No GIF: {exc}."
    small = []
    for f in rec.frames:
        img = Image.fromarray(np.ascontiguousarray(f[..., :3]))
        h = max(1, round(img.height * GIF_WIDTH / img.width))
        small.append(np.asarray(img.resize((GIF_WIDTH, h), Image.Resampling.BILINEAR)))
    path = save_gif(small, folder / f"match_{name}.gif", fps=8, min_width=GIF_WIDTH)
    who = ", ".join(f"{t} {p.version}" for t, p in rec.players.items())
    return path, (
        f"Run {name}, latest versions ({who}), env reset seed 0, "
        f"deterministic={str(bool(topts.get('deterministic', True))).lower()}: winner "
        f"{rec.winner or 'none (a draw)'} after {rec.length} steps "
        f"({len(rec.frames)} frames shown)."
    )
