"""Benchmark: a master tournament on the pack's batched core against per-copy envs.

Run as ``.venv/bin/python bench/bench_eval_batched.py [--rounds 3] [--episodes 3]
[--copies 64] [--max-cycles 1000]``. It trains a tiny arena run (``rounds + 1`` versions a
team), then plays its master tournament (every version of each team against every version
of the other, ``--episodes`` a cell, ``env.randomize=true``) twice in this one process:
``batched=true`` (:func:`spwrap.evaluation.engine.batched_runner.play_batched_episodes`, one
``BatchedArena`` of ``--copies`` copies) and ``batched=false`` (an ``ArenaEnv`` per copy),
each on a fresh copy of the run (an empty match cache, rows written to run.db). It prints
the env steps per second of each and their ratio; the outcomes of the two are compared too
(winners and lengths, which agree on the arena: its single env is a one-copy core).
"""

from __future__ import annotations

import argparse
import platform
import shutil
import tempfile
import time
from itertools import product
from pathlib import Path

from spwrap import api
from spwrap.evaluation.engine.evalrun import EvalRun
from spwrap.evaluation.engine.match_types import MatchSpec
from spwrap.evaluation.engine.runner import MatchRunner


def play(run_dir: Path, env: dict, episodes: int, copies: int, batched: bool) -> tuple:
    """The tournament's matches on a fresh copy of the run: (env steps, seconds, outcomes)."""
    with EvalRun(run_dir, env=env) as run:
        preds = [run.player(v) for v in run.versions("predator")]
        preys = [run.player(v) for v in run.versions("prey")]
        specs = [MatchSpec((a, b), episodes) for a, b in product(preds, preys)]
        for p in preds + preys:  # loading the versions is a one-off cost, not timed
            run.archive.policy(p.version)
        runner = MatchRunner(run.env, copies, batched=batched)
        t0 = time.perf_counter()
        results = runner.play(specs, [run])
        dt = time.perf_counter() - t0
        assert runner.on_core is batched
        out = [[(o.winner, o.length) for o in r.outcomes] for r in results]
    return runner.env_steps, dt, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=3)
    ap.add_argument("--copies", type=int, default=64)
    ap.add_argument("--max-cycles", type=int, default=1000)
    args = ap.parse_args()
    env = {"randomize": True, "max_cycles": args.max_cycles}
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "arena"
        train = ["env=arena", "env.max_cycles=50", f"rounds={args.rounds}", "n_envs=1"]
        api.run([*train, "steps_per_round=64", "algo.n_epochs=1", "seed=0", f"run_dir={base}"])
        rates, outs = {}, {}
        for batched in (True, False):
            run_dir = Path(tmp) / f"run_{batched}"
            shutil.copytree(base, run_dir)
            steps, dt, outs[batched] = play(run_dir, env, args.episodes, args.copies, batched)
            rates[batched] = steps / dt
            name = "batched=true " if batched else "batched=false"
            print(f"{name}: {steps} env steps in {dt:.2f} s = {steps / dt:,.0f} steps/s")
    same = outs[True] == outs[False]
    print(
        f"ratio batched/per-copy: {rates[True] / rates[False]:.1f}x "
        f"({args.rounds + 1} x {args.rounds + 1} versions, {args.episodes} episodes a cell, "
        f"{args.copies} copies; outcomes {'identical' if same else 'DIFFER'}; "
        f"{platform.processor() or platform.machine()}, 1 process)"
    )


if __name__ == "__main__":
    main()
