"""Benchmark: PPO training throughput on the arena, batched core vs per-copy env objects.

Both sides train the same PPO learner (64x64, n_epochs 1 so that env stepping matters) on
``n_envs`` copies of ``arena`` for the same number of timesteps against a frozen opponent:
once through :class:`~spwrap.env.vec.batched.BatchedSelfPlayVecEnv` over the pack's numpy core, once
through :class:`~spwrap.env.vec.selfplay.SelfPlayVecEnv` over ``n_envs`` ArenaEnv objects. Printed:
timesteps/s of each and the ratio, measured in this one process, alternating. numpy's BLAS
keeps one thread, as in the trainer (:mod:`spwrap.threads`); ``--blas-unlimited`` leaves it
as numpy starts it, to see what that limit is worth.

    .venv/bin/python bench/bench_train.py [--steps 16384] [--reps 2] [--blas-unlimited]
"""

from __future__ import annotations

import argparse
import time
from typing import cast

import numpy as np

from spwrap.builtin.sb3.register import PPOParams, make_ppo
from spwrap.env.copies import FixedOpponents
from spwrap.env.vec.batched import BatchedSelfPlayVecEnv
from spwrap.env.vec.selfplay import SelfPlayVecEnv
from spwrap.plugins.envpack import BatchedEnv
from spwrap.threads import one_blas_thread
from spwrap_arena.batched import BatchedArena
from spwrap_arena.env import ArenaEnv

TEAMS = {"predator": ["predator_*"], "prey": ["prey_*"]}


def rate(venv, steps: int) -> float:
    learner = make_ppo(venv, PPOParams(n_epochs=1, n_steps=128, batch_size=512), seed=0)
    learner.learn(128 * venv.num_envs)  # warm-up: first rollout and allocations
    t0 = time.perf_counter()
    learner.learn(steps)
    return steps / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=16384)
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--blas-unlimited", action="store_true")
    ap.add_argument("--tiny", action="store_true", help="n_envs = 2 only: a smoke run")
    args = ap.parse_args()
    if not args.blas_unlimited:
        one_blas_thread()  # for the whole process, as the trainer does while it trains
    print(
        f"{'n_envs':>6} {'per-copy steps/s':>17} {'batched steps/s':>16} {'batched/per-copy':>17}"
    )
    for n in (2,) if args.tiny else (8, 32, 128):
        # the opponent: a frozen (untrained) PPO predator, the same on both sides
        frozen = make_ppo(
            SelfPlayVecEnv([ArenaEnv], TEAMS, "predator", FixedOpponents({"prey": _Still()})),
            PPOParams(),
            seed=1,
        ).frozen(seed=0)
        pool = FixedOpponents({"predator": frozen})
        best = {"single": 0.0, "batched": 0.0}
        for _ in range(args.reps):
            v = SelfPlayVecEnv([ArenaEnv] * n, TEAMS, "prey", pool)
            best["single"] = max(best["single"], rate(v, args.steps))
            v.close()
            core = cast(BatchedEnv, BatchedArena(n))  # its spaces are Boxes: a BatchedEnv
            b = BatchedSelfPlayVecEnv(core, TEAMS, "prey", pool)
            best["batched"] = max(best["batched"], rate(b, args.steps))
        print(
            f"{n:>6} {best['single']:>17,.0f} {best['batched']:>16,.0f} "
            f"{best['batched'] / best['single']:>17.2f}"
        )


class _Still:
    """Stands for the prey while the frozen predator is made."""

    def act(self, obs, deterministic=False):
        return np.zeros((len(obs), 2), dtype=np.float32)


if __name__ == "__main__":
    main()
