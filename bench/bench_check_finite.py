"""Benchmark: what ``check_finite`` costs in a self-play rollout.

The same VecEnv steps the same rollout (random learner actions, a frozen PPO opponent as in
training) in blocks of ``--steps`` vector steps, alternately with the NaN/inf check on and
off, in this one process. Time is this process's CPU time (``time.process_time``, one torch
thread), so other processes on a shared machine disturb it less than wall time; printed are
the median over ``--reps`` pairs of (time on / time off) and the ratio of the fastest block of
each, so 1.010 means the check costs 1% of rollout time. On a busy machine both are noisy,
so the last column times the check's own work per vector step directly (``timeit`` of the
same ``np.isfinite`` calls on arrays of the same shapes, best of 5) over the fastest block's
time per step without the check: a stable estimate of the same share. Cases: ``toy`` (the cheapest env, the worst
case), ``mpe_tag`` over env objects (:class:`~spwrap.env.vec.selfplay.SelfPlayVecEnv`) and ``arena``'s
batched core (:class:`~spwrap.env.vec.batched.BatchedSelfPlayVecEnv`).

    .venv/bin/python bench/bench_check_finite.py [--steps 256] [--reps 15]
"""

from __future__ import annotations

import argparse
import math
import time
import timeit
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from spwrap.builtin.sb3.register import PPOParams, make_ppo
from spwrap.env.copies import FixedOpponents, all_finite
from spwrap.env.vec.batched import BatchedSelfPlayVecEnv
from spwrap.env.vec.selfplay import SelfPlayVecEnv
from spwrap.plugins.envpack import BatchedEnv, Opponent
from spwrap.plugins.registry import build_registry
from spwrap.policies.frozen import RandomOpponent


def set_check(venv, on: bool) -> None:
    venv.check_finite = on
    for m in getattr(venv, "matches", []):
        m.check_finite = on


def block(venv, actions: np.ndarray) -> float:
    t0 = time.process_time()
    for a in actions:
        venv.step(a)
    return time.process_time() - t0


def ratio(venv, steps: int, reps: int) -> tuple[float, float, float, float]:
    """(median of time on / time off, fastest on / fastest off, steps/s with the check on,
    fastest time per vector step with it off)."""
    rng = np.random.default_rng(0)
    space = venv.action_space
    actions: np.ndarray
    if isinstance(space, gym.spaces.Discrete):
        actions = rng.integers(0, int(space.n), (steps, venv.num_envs))
    else:
        assert isinstance(space, gym.spaces.Box)
        actions = rng.uniform(space.low, space.high, (steps, venv.num_envs, *space.shape))
        actions = actions.astype(np.float32)
    venv.reset()
    block(venv, actions[: steps // 4])  # warm-up
    ratios: list[float] = []
    times: dict[bool, list[float]] = {True: [], False: []}
    for i in range(reps):
        pair = {}
        for on in (True, False) if i % 2 == 0 else (False, True):
            set_check(venv, on)
            pair[on] = block(venv, actions)
            times[on].append(pair[on])
        ratios.append(pair[True] / pair[False])
    set_check(venv, True)
    return (
        float(np.median(ratios)),
        min(times[True]) / min(times[False]),
        steps * venv.num_envs / float(np.median(times[True])),
        min(times[False]) / steps,
    )


def direct(venv, per_step_off: float) -> float:
    """Time of the check's work in one vector step / time of one step without it."""
    if isinstance(venv, BatchedSelfPlayVecEnv):
        obs, rew = venv.obs.copy(), np.zeros(venv.alive.shape)

        def work() -> None:
            all_finite(obs)
            all_finite(rew)
    else:
        learner = venv.reset()  # the learner's buffer; the opponents' stack is the same size
        opp = learner.copy()
        rewards = [0.0] * len(venv.matches)

        def work() -> None:
            all_finite(learner)
            all_finite(opp)
            for r in rewards:  # EnvCopy.step: one isfinite of a float sum per copy
                math.isfinite(r)

    n = 2000
    best = min(timeit.repeat(work, number=n, repeat=5, timer=time.process_time)) / n
    return best / per_step_off


def frozen_opponent(make_venv: Callable[[], Any]) -> Opponent:
    return make_ppo(make_venv(), PPOParams(), seed=0).frozen(seed=0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=256, help="vector steps per block")
    ap.add_argument("--reps", type=int, default=15, help="on/off pairs")
    ap.add_argument("--tiny", action="store_true", help="2 copies only: a smoke run")
    args = ap.parse_args()
    torch.set_num_threads(1)
    reg = build_registry()
    print(
        f"{'case':<32} {'slots':>6} {'steps/s (on)':>13} {'on/off median':>14} "
        f"{'on/off fastest':>15} {'check/step direct':>18}"
    )

    def report(name: str, venv) -> None:
        med, fastest, rate, per_step = ratio(venv, args.steps, args.reps)
        share = direct(venv, per_step)
        print(
            f"{name:<32} {venv.num_envs:>6} {rate:>13,.0f} {med:>14.3f} {fastest:>15.3f} "
            f"{share:>17.2%}"
        )
        venv.close()

    sizes = (2,) if args.tiny else (8, 32)
    for pack_name in ("toy", "mpe_tag"):
        pack = reg.env_pack(pack_name)
        params = pack.params({})
        make = lambda: pack.make_env(params)  # noqa: E731
        probe = make()
        teams = pack.team_spec(params).resolve(probe.possible_agents)
        bot = RandomOpponent(probe.action_space(teams["predator"][0]), seed=0)
        frozen = frozen_opponent(
            lambda: SelfPlayVecEnv([make], teams, "prey", FixedOpponents({"predator": bot}))
        )
        for e in sizes:
            report(
                f"{pack_name} SelfPlayVecEnv E={e}",
                SelfPlayVecEnv([make] * e, teams, "predator", FixedOpponents({"prey": frozen})),
            )
    pack = reg.env_pack("arena")
    params = pack.params({})

    def batched(params: Any, copies: int) -> BatchedEnv:
        core = pack.make_batched_env(params, copies)
        assert core is not None, "the arena has a batched core"
        return core

    probe = pack.make_env(params)
    teams = pack.team_spec(params).resolve(probe.possible_agents)
    bot = RandomOpponent(probe.action_space(teams["predator"][0]), seed=0)
    frozen = frozen_opponent(
        lambda: BatchedSelfPlayVecEnv(
            batched(params, 1), teams, "prey", FixedOpponents({"predator": bot})
        )
    )
    for b in (2,) if args.tiny else (32, 128):
        report(
            f"arena BatchedSelfPlayVecEnv B={b}",
            BatchedSelfPlayVecEnv(
                batched(params, b),
                teams,
                "predator",
                FixedOpponents({"prey": frozen}),
            ),
        )


if __name__ == "__main__":
    main()
