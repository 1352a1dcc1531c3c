"""Benchmark of the drones env: env steps/s against a raw PyBullet loop of the same physics.

The raw loop steps the same bodies (floor plane plus one Crazyflie per agent, built by the
same code) with the same substeps and the same external forces and torques (those of the
hover rpm, applied through :func:`spwrap_drones.crazyflie.step_physics`, the env's own
physics call), but reads no state and builds no observation, runs no PID and no PettingZoo
bookkeeping. The ratio env/raw is the share of the env's time spent in physics; the target
is >= 0.7.

The env runs with random actions (pre-sampled, so that sampling is not timed), resetting
when an episode ends; resets are timed as part of the env.

Run: ``.venv/bin/python bench/bench_drones.py [--steps 5000] [--repeats 5]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pybullet as p
from spwrap_drones.crazyflie import CF2X, build_drone, step_physics
from spwrap_drones.env import DronesParallelEnv


def env_rate(steps: int, repeats: int, **kwargs: object) -> float:
    """Best env steps/s over ``repeats`` runs of ``steps`` steps with random actions."""
    env = DronesParallelEnv(**kwargs)
    rng = np.random.default_rng(0)
    shape = env.action_space(env.possible_agents[0]).shape
    plans = [
        [
            {a: rng.uniform(-1, 1, shape).astype(np.float32) for a in env.possible_agents}
            for _ in range(steps)
        ]
        for _ in range(repeats)
    ]
    best = 0.0
    episodes = 0
    for plan in plans:
        env.reset(seed=0)
        start = time.perf_counter()
        for actions in plan:
            env.step(actions)
            if not env.agents:
                env.reset()
                episodes += 1
        best = max(best, steps / (time.perf_counter() - start))
    env.close()
    print(f"    ({episodes} episode ends during the env runs)")
    return best


def raw_rate(steps: int, repeats: int, n_drones: int, substeps: int) -> float:
    """Best control steps/s of bare PyBullet: same bodies, forces and substeps."""
    client = p.connect(p.DIRECT)
    p.setGravity(0.0, 0.0, -CF2X.gravity, physicsClientId=client)
    p.setTimeStep(1.0 / 240.0, physicsClientId=client)
    plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
    p.createMultiBody(0.0, plane, physicsClientId=client)
    bodies = [build_drone(client, CF2X, (-1.0 + i * 0.5, 0.0, 1.0)) for i in range(n_drones)]
    hover = CF2X.command_from_rpm([CF2X.hover_rpm] * 4)
    commands = [hover] * n_drones
    positions = CF2X.motor_positions
    best = 0.0
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(steps):
            step_physics(client, bodies, commands, positions, substeps)
        best = max(best, steps / (time.perf_counter() - start))
    p.disconnect(physicsClientId=client)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    cases = [
        ("1v1 vel", {"n_predators": 1, "n_prey": 1, "action": "vel"}),
        ("1v1 rpm", {"n_predators": 1, "n_prey": 1, "action": "rpm"}),
        ("2v2 vel", {"n_predators": 2, "n_prey": 2, "action": "vel"}),
    ]
    print(f"{args.steps} steps x {args.repeats} repeats, best run; physics 240 Hz, control 48 Hz")
    for label, kwargs in cases:
        n = kwargs["n_predators"] + kwargs["n_prey"]
        env = env_rate(args.steps, args.repeats, **kwargs)
        raw = raw_rate(args.steps, args.repeats, n, substeps=5)
        print(
            f"{label}: env {env:8.0f} steps/s   raw pybullet {raw:8.0f} steps/s   "
            f"ratio {env / raw:.2f}"
        )


if __name__ == "__main__":
    main()
