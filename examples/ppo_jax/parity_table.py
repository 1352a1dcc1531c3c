"""The learning-parity table of a sweep over ``algo=ppo,ppo_jax`` (and seeds): per backend,
the mean over seeds and its 95% Student-t interval of each run's master-tournament progress
score and of its last gauntlet (``eval_every``: the win rates in ``metrics.csv``), and the
training wall time.

    spwrap sweep env=arena algo=ppo,ppo_jax seed=0,1,2 sampler=uniform rounds=12 \\
        steps_per_round=30000 n_envs=8 eval_every=4 threads=1 sweep_dir=sweeps/parity-arena
    python examples/ppo_jax/parity_table.py sweeps/parity-arena [--every 1 --episodes 10]
"""

from __future__ import annotations

import argparse
import csv
from collections import defaultdict
from pathlib import Path

import yaml

from spwrap import api
from spwrap.evaluation.stats import mean_ci


def last_gauntlet(run: Path) -> dict[str, float]:
    """``team vs reference`` -> the win rate of the run's last gauntlet."""
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    out: dict[str, float] = {}
    for row in rows:
        for key, value in row.items():
            if key.startswith("gauntlet_") and value:
                out[f"{row['team']} vs {key.removeprefix('gauntlet_')}"] = float(value)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweep", type=Path, help="the sweep directory")
    parser.add_argument("--every", type=int, default=1, help="tournament: every k-th version")
    parser.add_argument("--episodes", type=int, default=10, help="tournament: episodes a match")
    args = parser.parse_args()
    values: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    for run in sorted(p.parent for p in args.sweep.glob("*/run.db")):
        cfg = yaml.safe_load((run / "config.yaml").read_text())
        algo = cfg["algo"]["name"]
        res = api.tournament(run, [f"every={args.every}", f"episodes={args.episodes}"])
        values[algo]["tournament progress"].append(float(res.matrices[0].progress))
        for key, rate in last_gauntlet(run).items():
            values[algo][f"last gauntlet, {key}"].append(rate)
        seconds = sum(float(r["seconds"]) for r in csv.DictReader((run / "metrics.csv").open()))
        values[algo]["training wall time, s"].append(seconds)
    algos = sorted(values)
    measures = sorted({m for a in algos for m in values[a]}, key=lambda m: (m[0] != "t", m))
    print(
        "| measure | "
        + " | ".join(f"{a} (n={len(values[a]['tournament progress'])})" for a in algos)
        + " |"
    )
    print("| --- |" + " --- |" * len(algos))
    for m in measures:
        cells = []
        for a in algos:
            ci = mean_ci(values[a][m])
            half = ci.half_width if ci.half_width is not None else float("nan")
            cells.append(f"{ci.mean:.3f} [{ci.mean - half:.3f}, {ci.mean + half:.3f}]")
        print(f"| {m} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
