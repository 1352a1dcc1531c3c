"""Benchmark: a run of ``population_size=2`` with its learners trained at once vs in turn.

The same run (``arena`` with 250-step episodes, PPO with the thesis' defaults, a budget
where training dominates: a few seconds per phase) is trained in this one process with
``executor=null`` (each learner's phase here, one after another, on the run's ``threads=1``
torch thread) and with ``executor=local`` (the two learners of a team train at once in two
worker processes, one torch thread each; the driver commits their phases in order); for
reference also ``executor=null threads=2`` (one learner at a time on both cores: a
different run, since the thread count changes the weights). Printed: wall time, seconds per
phase, the speed-up over each sequential run, and whether each run is the same run as the
first (every version's sha256, the picks, the episodes). ``--ray`` adds ``executor=ray`` (a
local Ray of ``--workers`` CPUs, started first and not timed). Each mode runs ``--reps``
times in alternating order and the best time counts (the load of a shared machine comes and
goes).

    .venv/bin/python bench/bench_populations.py [--rounds 2] [--steps 16384] [--reps 2] [--ray]
"""

from __future__ import annotations

import argparse
import os
import shutil
import sqlite3
import tempfile
import time
from pathlib import Path

from spwrap import api

FACTS = (
    "SELECT id, sha256 FROM versions ORDER BY id",
    "SELECT round, team, population, opponent_team, opponent_version FROM picks ORDER BY id",
    "SELECT round, team, population, opponents, winner, length FROM episodes ORDER BY id",
)


def facts(run_dir: Path) -> list[list[tuple]]:
    conn = sqlite3.connect(run_dir / "run.db")
    try:
        return [conn.execute(q).fetchall() for q in FACTS]
    finally:
        conn.close()


def timed(args: list[str]) -> float:
    t0 = time.perf_counter()
    api.run(args)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--steps", type=int, default=16384, help="steps_per_round")
    ap.add_argument("--n-envs", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2, help="max_parallel (and Ray's CPUs)")
    ap.add_argument("--reps", type=int, default=2, help="runs of each mode (best kept)")
    ap.add_argument("--ray", action="store_true", help="also time executor=ray")
    opts = ap.parse_args()
    base = [
        "env=arena",
        "env.max_cycles=250",
        "population_size=2",
        f"rounds={opts.rounds}",
        f"steps_per_round={opts.steps}",
        f"n_envs={opts.n_envs}",
        "seed=0",
    ]
    phases = opts.rounds * 2 * 2
    tmp = Path(tempfile.mkdtemp(prefix="bench-populations-"))
    modes: list[tuple[str, list[str]]] = [
        ("null", []),
        ("null, 2 thr", ["threads=2"]),
        ("local", ["executor=local", f"max_parallel={opts.workers}"]),
    ]
    if opts.ray:
        import ray

        ray.init(num_cpus=opts.workers, include_dashboard=False, log_to_driver=False)
        modes.append(("ray", ["executor=ray", f"max_parallel={opts.workers}"]))
    best = {name: float("inf") for name, _ in modes}
    load = os.getloadavg()[0]
    try:
        for rep in range(opts.reps):  # alternating order, the best of each: a shared machine
            for k in range(len(modes)) if rep % 2 == 0 else reversed(range(len(modes))):
                name, extra = modes[k]
                wall = timed([*base, *extra, f"run_dir={tmp / f'{k}-{rep}'}"])
                best[name] = min(best[name], wall)
        first = facts(tmp / "0-0")
        print(
            f"arena, population_size=2, {opts.rounds} rounds x 2 teams x 2 learners = "
            f"{phases} phases of {opts.steps} steps (n_envs {opts.n_envs}); best of "
            f"{opts.reps}; load average {load:.1f} before, {os.getloadavg()[0]:.1f} after"
        )
        print(
            f"{'executor':>12} {'wall s':>8} {'s/phase':>8} {'vs null':>8} "
            f"{'vs null 2 thr':>13}  same run"
        )
        ref, ref2 = best[modes[0][0]], best[modes[1][0]]
        for k, (name, _) in enumerate(modes):
            wall = best[name]
            print(
                f"{name:>12} {wall:>8.1f} {wall / phases:>8.2f} {ref / wall:>8.2f} "
                f"{ref2 / wall:>13.2f}  {facts(tmp / f'{k}-0') == first}"
            )
    finally:
        if opts.ray:
            ray.shutdown()
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":  # the local workers are spawned: they import this file
    main()
