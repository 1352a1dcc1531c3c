"""Benchmark: what a frozen opponent costs in a self-play rollout.

For E = 1, 8, 32 env copies of ``mpe_tag`` (1 vs 1), step a SelfPlayVecEnv whose opponent is
(a) a frozen PPO policy (64x64 MLP, one batched forward pass per step for all E copies) and
(b) uniformly random actions, with random learner actions in both, and print the env steps/s
of each and their ratio, all measured in this one process. Each is measured ``--reps`` times,
interleaved, and the median is shown. The raw column steps the bare ParallelEnv (one copy)
with random actions: the cost of the env itself.

    .venv/bin/python bench/bench_selfplay.py [--seconds 3]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import spwrap_mpe.plugin as mpe_plugin
from spwrap.builtin.sb3.register import PPOParams, make_ppo
from spwrap.env.copies import FixedOpponents
from spwrap.env.vec.selfplay import SelfPlayVecEnv
from spwrap.plugins.registry import build_registry
from spwrap.policies.frozen import RandomOpponent


def rate(venv: SelfPlayVecEnv, seconds: float) -> float:
    """Env steps per second (vector steps x copies) over about ``seconds``."""
    rng = np.random.default_rng(0)
    space = venv.action_space
    assert isinstance(space, gym.spaces.Box)  # mpe_tag's continuous actions
    venv.reset()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        actions = rng.uniform(space.low, space.high, (16, venv.num_envs, *space.shape))
        for a in actions.astype(np.float32):
            venv.step(a)
        n += 16
    return n * len(venv.matches) / (time.perf_counter() - t0)


def raw_rate(env, seconds: float) -> float:
    """Env steps per second of the bare ParallelEnv with random actions."""
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    spaces = {a: env.action_space(a) for a in env.possible_agents}
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        if not env.agents:
            env.reset()
        env.step(
            {a: rng.uniform(spaces[a].low, spaces[a].high).astype(np.float32) for a in env.agents}
        )
        n += 1
    return n / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=1.0, help="per measurement")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--tiny", action="store_true", help="E = 2 only: a smoke run")
    args = ap.parse_args()
    # Only the pack it measures: another installed plugin cannot stop the benchmark.
    pack = build_registry([mpe_plugin], autoload=False).env_pack("mpe_tag")
    params = pack.params({})
    make = lambda: pack.make_env(params)  # noqa: E731
    teams = pack.team_spec(params).resolve(make().possible_agents)
    probe = make()
    random_prey = RandomOpponent(probe.action_space("agent_0"), seed=0)
    # A real frozen prey: the export of a PPO learner's policy.
    venv = SelfPlayVecEnv(
        [make],
        teams,
        "prey",
        FixedOpponents({"predator": RandomOpponent(probe.action_space("adversary_0"), seed=0)}),
    )
    frozen_prey = make_ppo(venv, PPOParams(), seed=0).frozen(seed=0)
    raw = float(np.median([raw_rate(make(), args.seconds) for _ in range(args.reps)]))
    print(f"raw mpe_tag ParallelEnv, 1 copy: {raw:,.0f} env steps/s")
    print(f"{'E':>4} {'random opp steps/s':>20} {'frozen opp steps/s':>20} {'frozen/random':>14}")
    for e in (2,) if args.tiny else (1, 8, 32):
        rates: dict[str, list[float]] = {"random": [], "frozen": []}
        for _ in range(args.reps):
            for name, opp in (("random", random_prey), ("frozen", frozen_prey)):
                v = SelfPlayVecEnv([make] * e, teams, "predator", FixedOpponents({"prey": opp}))
                rates[name].append(rate(v, args.seconds))
                v.close()
        r, f = float(np.median(rates["random"])), float(np.median(rates["frozen"]))
        print(f"{e:>4} {r:>20,.0f} {f:>20,.0f} {f / r:>14.3f}")


if __name__ == "__main__":
    main()
