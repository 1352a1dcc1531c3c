"""Benchmark: env steps per second of the arena pack against raw mpe2 simple_tag (1 vs 1).

Run as ``.venv/bin/python bench/bench_arena.py [--seconds 3] [--copies 256]``. Every env gets
uniform random actions and is reset when its episode ends; a call of ``BatchedArena.step``
counts as ``B`` env steps. All three run in this one process, one after another, and the
table ends with the ratios to mpe2 (the target for the batch is at least 50x).
"""

from __future__ import annotations

import argparse
import platform
import time
from collections.abc import Callable

import numpy as np

from spwrap_arena import ArenaEnv, BatchedArena


def timed(step: Callable[[], int], seconds: float) -> float:
    """Call ``step`` (which returns the env steps it made) for ``seconds``; steps per second."""
    for _ in range(20):  # warm up caches and lazy imports
        step()
    done, start = 0, time.perf_counter()
    while True:
        for _ in range(50):
            done += step()
        elapsed = time.perf_counter() - start
        if elapsed >= seconds:
            return done / elapsed


def parallel_stepper(env) -> Callable[[], int]:
    """One env step of a PettingZoo ParallelEnv with random actions, resetting at the end."""
    env.reset(seed=0)
    for agent in env.possible_agents:
        env.action_space(agent).seed(0)

    def step() -> int:
        env.step({a: env.action_space(a).sample() for a in env.agents})
        if not env.agents:
            env.reset()
        return 1

    return step


def batched_stepper(copies: int) -> Callable[[], int]:
    """One call of ``BatchedArena.step`` with random actions, resetting finished copies."""
    arena = BatchedArena(copies, randomize=True)
    arena.reset(seed=0)
    rng = np.random.default_rng(0)
    shape = (copies, arena.n_agents, 2)

    def step() -> int:
        out = arena.step(rng.uniform(-1.0, 1.0, size=shape))
        finished = out.winner > 0
        if finished.any():
            arena.reset_copies(finished)
        return copies

    return step


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="time per measurement")
    parser.add_argument("--copies", type=int, default=256, help="copies B of the batch")
    args = parser.parse_args()

    from spwrap_mpe.simple_tag import simple_tag

    mpe = simple_tag().parallel_env(
        num_good=1, num_adversaries=1, num_obstacles=0, continuous_actions=True, max_cycles=1000
    )
    rows = [
        ("mpe2 simple_tag 1v1 (raw)", timed(parallel_stepper(mpe), args.seconds)),
        ("ArenaEnv 1v1 (single)", timed(parallel_stepper(ArenaEnv(randomize=True)), args.seconds)),
        (
            f"BatchedArena 1v1 B={args.copies}",
            timed(batched_stepper(args.copies), args.seconds),
        ),
    ]
    base = rows[0][1]
    print(f"# {platform.processor() or platform.machine()}, numpy {np.__version__}")
    print(f"{'env':<34}{'env steps/s':>14}{'x mpe2':>10}")
    for name, rate in rows:
        print(f"{name:<34}{rate:>14,.0f}{rate / base:>10.1f}")
    print(f"batched / mpe2 ratio: {rows[2][1] / base:.1f}x (target >= 50x)")


if __name__ == "__main__":
    main()
