"""Benchmark: mpe_tag's batched core against mpe2, per step and end to end, in one process.

What is timed:

1. env steps: ``B`` copies of the pack's env (:class:`~spwrap_mpe.tag.TagEpisode` over mpe2's
   simple_tag, stepped one after another) against :class:`~spwrap_mpe.batched.BatchedTag` of
   ``B`` copies, the same random actions (pre-drawn), finished copies reset; copy-steps/s.
   Before anything is timed both play the same actions and their observations and rewards
   are compared bit for bit.
2. end to end: ``spwrap run env=mpe_tag`` (PPO, ``n_envs=B``, ``rounds`` x
   ``steps_per_round``, both teams, ``seed=0``) with the batched core (``batched=true``, the
   default) and without (``batched=false``), each in a scratch run directory; training
   timesteps/s = every team's timesteps over the run's wall time.

The two sides alternate ``--reps`` times, the best counts (the machine is shared; the load
average is printed, so the figures are as good as that load). numpy's BLAS keeps one thread,
as in the trainer (:mod:`spwrap.threads`).

    .venv/bin/python bench/bench_mpe_step.py [--copies 8] [--steps 2000] [--reps 3]
        [--train-steps 4096] [--rounds 1]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from spwrap import api
from spwrap.threads import one_blas_thread
from spwrap_mpe.batched import BatchedTag
from spwrap_mpe.plugin import MpeTagPack
from spwrap_mpe.tag import MpeTagParams

PACK = MpeTagPack()


def actions(n: int, copies: int, agents: int, seed: int = 0) -> np.ndarray:
    """``(n, B, N, 5)`` float32 random actions in ``[0, 1]``."""
    return np.random.default_rng(seed).uniform(0, 1, (n, copies, agents, 5)).astype(np.float32)


def mpe2_rate(copies: int, acts: np.ndarray) -> float:
    """Copy-steps/s of ``copies`` pack envs (mpe2), reset where finished."""
    params = MpeTagParams()
    envs = [PACK.make_env(params) for _ in range(copies)]
    names = envs[0].possible_agents
    for i, env in enumerate(envs):
        env.reset(seed=i)
    t0 = time.perf_counter()
    for a in acts:
        for c, env in enumerate(envs):
            env.step({n: a[c, j] for j, n in enumerate(names)})
            if not env.agents:
                env.reset()
    return len(acts) * copies / (time.perf_counter() - t0)


def core_rate(copies: int, acts: np.ndarray) -> float:
    """Copy-steps/s of the batched core of ``copies`` copies, reset where finished."""
    core = BatchedTag(copies, MpeTagParams())
    core.reset(seed=0)
    t0 = time.perf_counter()
    for a in acts:
        out = core.step(a)
        done = out.terminated[:, 0] | out.truncated[:, 0]
        if done.any():
            core.reset_copies(done)
    return len(acts) * copies / (time.perf_counter() - t0)


def same_outputs(copies: int, acts: np.ndarray) -> None:
    """Both play ``acts``: observations and rewards must agree bit for bit."""
    params = MpeTagParams()
    envs = [PACK.make_env(params) for _ in range(copies)]
    names = envs[0].possible_agents
    obs = [env.reset(seed=i)[0] for i, env in enumerate(envs)]
    core = BatchedTag(copies, params)
    got = core.reset(seed=0)
    for a in acts:
        for c in range(copies):
            for j, n in enumerate(names):
                assert (got[c, j, : len(obs[c][n])] == obs[c][n]).all(), "observations differ"
        out = core.step(a)
        for c, env in enumerate(envs):
            obs[c], rew, *_ = env.step({n: a[c, j] for j, n in enumerate(names)})
            assert all(out.rewards[c, j] == rew[n] for j, n in enumerate(names)), "rewards"
            if not env.agents:
                obs[c] = env.reset()[0]
        done = out.terminated[:, 0] | out.truncated[:, 0]
        got = core.reset_copies(done) if done.any() else out.obs


def train_rate(batched: bool, copies: int, steps: int, rounds: int, root: Path) -> float:
    """Training timesteps/s of one ``spwrap run env=mpe_tag`` (both teams, whole wall)."""
    run_dir = root / f"run-{'batched' if batched else 'percopy'}-{time.monotonic_ns()}"
    t0 = time.perf_counter()
    api.run(
        [
            "env=mpe_tag",
            f"n_envs={copies}",
            f"rounds={rounds}",
            f"steps_per_round={steps}",
            f"batched={str(batched).lower()}",
            "seed=0",
            f"run_dir={run_dir}",
        ]
    )
    wall = time.perf_counter() - t0
    return 2 * rounds * steps / wall  # two teams train steps_per_round each round


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--copies", type=int, default=8)
    ap.add_argument("--steps", type=int, default=2000, help="env steps per timing")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--train-steps", type=int, default=4096, help="steps_per_round")
    ap.add_argument("--rounds", type=int, default=1)
    args = ap.parse_args()
    one_blas_thread()
    warnings.filterwarnings("ignore", "round 0 .*no episode finished")  # the warm-up's
    B = args.copies
    acts = actions(args.steps, B, 2)
    same_outputs(B, acts[: min(len(acts), 300)])
    print(f"load average before: {os.getloadavg()[0]:.1f}")
    best = {"mpe2": 0.0, "core": 0.0}
    for _ in range(args.reps):
        best["mpe2"] = max(best["mpe2"], mpe2_rate(B, acts))
        best["core"] = max(best["core"], core_rate(B, acts))
    print(f"{'B':>3} {'mpe2 steps/s':>13} {'core steps/s':>13} {'speedup':>8}")
    print(
        f"{B:>3} {best['mpe2']:>13,.0f} {best['core']:>13,.0f} {best['core'] / best['mpe2']:>7.1f}x"
    )
    train = {True: 0.0, False: 0.0}
    with tempfile.TemporaryDirectory(prefix="bench_mpe_") as tmp:
        for batched in (True, False):  # warm-up: imports, first allocations
            train_rate(batched, B, 64, 1, Path(tmp))
        for _ in range(args.reps):
            for batched in (True, False):
                rate = train_rate(batched, B, args.train_steps, args.rounds, Path(tmp))
                train[batched] = max(train[batched], rate)
    print(
        f"{'n_envs':>6} {'batched=false ts/s':>19} {'batched=true ts/s':>18} "
        f"{'end to end ratio batched/per-copy':>34}"
    )
    print(
        f"{B:>6} {train[False]:>19,.0f} {train[True]:>18,.0f} {train[True] / train[False]:>33.2f}x"
    )
    print(f"load average after: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
