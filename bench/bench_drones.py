"""Benchmark of the drones env: env steps/s against a raw PyBullet loop of the same physics.

The raw loop steps the same bodies (floor plane plus one Crazyflie per agent, built by the
same code) with the same substeps and the same external forces and torques (those of the
hover rpm, applied through :func:`spwrap_drones.crazyflie.step_physics`, the env's own
physics call), but reads no state and builds no observation, runs no PID and no PettingZoo
bookkeeping. The ratio env/raw is the share of the env's time spent in physics; the target
is >= 0.7.

The env runs with random actions (pre-sampled, so that sampling is not timed), resetting
when an episode ends; resets are timed as part of the env. Env and raw passes alternate and
the best pass of each counts, so that both see the same machine load.

Run: ``.venv/bin/python bench/bench_drones.py [--steps 3000] [--repeats 9]``
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np
import pybullet as p

from spwrap_drones.crazyflie import CF2X, build_drone, step_physics
from spwrap_drones.env import DronesParallelEnv


class EnvLoop:
    """The env stepped with pre-sampled random actions, resetting when an episode ends."""

    def __init__(self, steps: int, **kwargs: Any) -> None:
        self.env = DronesParallelEnv(**kwargs)
        rng = np.random.default_rng(0)
        shape = self.env.action_space(self.env.possible_agents[0]).shape
        self.plan = [
            {a: rng.uniform(-1, 1, shape).astype(np.float32) for a in self.env.possible_agents}
            for _ in range(steps)
        ]
        self.episodes = 0
        self.env.reset(seed=0)

    def run(self) -> float:
        """Steps/s of one pass over the plan."""
        env = self.env
        start = time.perf_counter()
        for actions in self.plan:
            env.step(actions)
            if not env.agents:
                env.reset()
                self.episodes += 1
        return len(self.plan) / (time.perf_counter() - start)

    def close(self) -> None:
        self.env.close()


class RawLoop:
    """Bare PyBullet: the same bodies, forces and substeps, nothing else."""

    def __init__(self, steps: int, n_drones: int, substeps: int) -> None:
        self.steps = steps
        self.substeps = substeps
        self.client = p.connect(p.DIRECT)
        p.setGravity(0.0, 0.0, -CF2X.gravity, physicsClientId=self.client)
        p.setTimeStep(1.0 / 240.0, physicsClientId=self.client)
        plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=self.client)
        p.createMultiBody(0.0, plane, physicsClientId=self.client)
        self.bodies = [
            build_drone(self.client, CF2X, (-1.0 + i * 0.5, 0.0, 1.0)) for i in range(n_drones)
        ]
        self.commands = [CF2X.command_from_rpm([CF2X.hover_rpm] * 4)] * n_drones

    def run(self) -> float:
        """Control steps/s of one pass."""
        client, bodies, commands = self.client, self.bodies, self.commands
        positions, substeps = CF2X.motor_positions, self.substeps
        start = time.perf_counter()
        for _ in range(self.steps):
            step_physics(client, bodies, commands, positions, substeps)
        return self.steps / (time.perf_counter() - start)

    def close(self) -> None:
        p.disconnect(physicsClientId=self.client)


def compare(steps: int, repeats: int, **kwargs: object) -> tuple[float, float, int]:
    """Best env and raw steps/s, measured in alternation so that both see the same load."""
    env = EnvLoop(steps, **kwargs)
    raw = RawLoop(steps, len(env.env.possible_agents), env.env.substeps)
    best_env = best_raw = 0.0
    for _ in range(repeats):
        best_env = max(best_env, env.run())
        best_raw = max(best_raw, raw.run())
    env.close()
    raw.close()
    return best_env, best_raw, env.episodes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=9)
    args = parser.parse_args()
    cases = [
        ("1v1 vel", {"n_predators": 1, "n_prey": 1, "action": "vel"}),
        ("1v1 rpm", {"n_predators": 1, "n_prey": 1, "action": "rpm"}),
        ("2v2 vel", {"n_predators": 2, "n_prey": 2, "action": "vel"}),
        ("1v1 vel 24 Hz", {"n_predators": 1, "n_prey": 1, "action": "vel", "control_hz": 24}),
    ]
    print(f"{args.steps} steps x {args.repeats} repeats, best pass; physics 240 Hz, control 48 Hz")
    for label, kwargs in cases:
        env, raw, episodes = compare(args.steps, args.repeats, **kwargs)
        print(
            f"{label:14s} env {env:8.0f} steps/s   raw pybullet {raw:8.0f} steps/s   "
            f"ratio {env / raw:.2f}   ({episodes} resets in the env runs)"
        )


if __name__ == "__main__":
    main()
