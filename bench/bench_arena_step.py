"""Benchmark: the arena's per-step path against an older commit of it, in one process.

What is timed: ``BatchedArena.step`` (random actions, finished copies reset) and a whole
``BatchedSelfPlayVecEnv.step`` (``step_async`` + ``step_wait``: the core, a frozen MLP
opponent's numpy forward pass, the VecEnv's bookkeeping), at each ``--copies``. The
reference is the code of ``--ref`` (a commit; the default is the last one before the arena's
speed work), read with ``git show`` into a scratch package: the arena pack's modules, the
batched VecEnv and the frozen policy. Reference and current run alternately, ``--reps``
times each, the best counts (the machine is shared: load comes and goes, and the load
average is printed). Both are fed the same seeds and actions, and their outputs are
compared bit for bit before anything is timed. numpy's BLAS keeps one thread, as in the
trainer (:mod:`spwrap.threads`).

    .venv/bin/python bench/bench_arena_step.py [--copies 8 128] [--reps 7] [--steps 400]
"""

from __future__ import annotations

import argparse
import hashlib
import importlib
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import gymnasium as gym
import numpy as np

from spwrap.env.copies import FixedOpponents
from spwrap.env.vec.batched import BatchedSelfPlayVecEnv
from spwrap.policies import FrozenPolicy, make_arch
from spwrap.threads import one_blas_thread
from spwrap_arena.batched import BatchedArena

ROOT = Path(__file__).resolve().parents[1]
#: the arena's code before its speed work (the golden trajectories were recorded with it)
REF = "7fb54fb"
PACK = "plugins/spwrap_arena/src/spwrap_arena"
TEAMS = {"predator": ["predator_*"], "prey": ["prey_*"]}
#: modules of ``ref``'s imports that moved since (the packages by concept)
MOVED = {
    "spwrap.rewards ": "spwrap.env.rewards ",
    "spwrap.normalize ": "spwrap.policies.normalize ",
    "OpponentPool": "OpponentSource",
    "spwrap.envcopy ": "spwrap.env.copies ",
    "spwrap.envpack ": "spwrap.plugins.envpack ",
    "spwrap.teams ": "spwrap.env.teams ",
    "spwrap.selfplay ": "spwrap.env.vec.selfplay ",
    "spwrap.batched ": "spwrap.env.vec.batched ",
    "spwrap.gym_view ": "spwrap.env.vec.gym_view ",
    "spwrap.backends ": "spwrap.plugins.backend ",
    "spwrap.registry ": "spwrap.plugins.registry ",
    "spwrap.samplers ": "spwrap.plugins.sampler ",
    "spwrap.hookspecs ": "spwrap.plugins.hookspecs ",
    "spwrap.budget ": "spwrap.training.memory ",
    "spwrap.trainer ": "spwrap.training.trainer ",
}


def load_reference(ref: str) -> tuple[ModuleType, ModuleType, ModuleType]:
    """The arena core, batched VecEnv and frozen policy modules of commit ``ref``."""
    pkg = Path(tempfile.mkdtemp(prefix="arena_ref_")) / "arena_ref"
    pkg.mkdir()
    files = {f"{PACK}/{m}.py": m for m in ("physics", "sensors", "params", "bots", "batched")}
    files.update({"src/spwrap/batched.py": "venv", "src/spwrap/policies.py": "policies"})
    for path, name in files.items():
        text = subprocess.run(
            ["git", "show", f"{ref}:{path}"], cwd=ROOT, check=True, capture_output=True, text=True
        ).stdout
        for before, after in MOVED.items():  # the package layout changed after ``ref``
            text = text.replace(before, after)
        (pkg / f"{name}.py").write_text(text.replace("spwrap_arena", "arena_ref"))
    (pkg / "__init__.py").write_text("")
    sys.path.insert(0, str(pkg.parent))
    batched, venv, policies = (
        importlib.import_module(f"arena_ref.{m}") for m in ("batched", "venv", "policies")
    )
    return batched, venv, policies


def frozen(policy_cls: type, seed: int = 0) -> Any:
    """A gaussian 64x64 tanh MLP with seeded random weights (an untrained PPO's shape)."""
    rng = np.random.default_rng(seed)
    box = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    arch = make_arch(gym.spaces.Box(0.0, 1.0, (24,), np.float32), box, "gaussian", 2, "tanh")
    tensors = {
        "hidden.0.weight": rng.normal(0.0, 0.3, (64, 24)),
        "hidden.0.bias": rng.normal(0.0, 0.1, 64),
        "hidden.1.weight": rng.normal(0.0, 0.2, (64, 64)),
        "hidden.1.bias": rng.normal(0.0, 0.1, 64),
        "head.weight": rng.normal(0.0, 0.3, (2, 64)),
        "head.bias": np.zeros(2),
        "log_std": np.full(2, -0.5),
    }
    return policy_cls(tensors, arch, seed=seed)


def core_stepper(arena_cls: type, copies: int) -> tuple[Callable[[], Any], Callable[[], str]]:
    """A step of a randomized core with seeded random actions (finished copies reset), and
    the digest of everything it returned so far."""
    arena = arena_cls(copies, randomize=True, min_separation=200.0, max_cycles=200)
    h = hashlib.sha256(arena.reset(seed=0).tobytes())
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1.0, 1.0, (64, copies, arena.n_agents, 2))
    t = [0]

    def step() -> None:
        out = arena.step(actions[t[0] % 64])
        t[0] += 1
        for a in out:
            h.update(a.tobytes())
        finished = out.winner > 0
        if finished.any():
            h.update(arena.reset_copies(finished).tobytes())

    return step, h.hexdigest


def venv_stepper(
    arena_cls: type, venv_cls: type, policy_cls: type, copies: int
) -> tuple[Callable[[], Any], Callable[[], str]]:
    """A step of the batched VecEnv, the prey learning against a frozen predator."""
    core = arena_cls(copies, randomize=True, min_separation=200.0, max_cycles=200)
    venv = venv_cls(core, TEAMS, "prey", FixedOpponents({"predator": frozen(policy_cls)}))
    venv.seed(0)
    h = hashlib.sha256(venv.reset().tobytes())
    rng = np.random.default_rng(2)
    actions = rng.uniform(-1.0, 1.0, (64, venv.num_envs, 2)).astype(np.float32)
    t = [0]

    def step() -> None:
        venv.step_async(actions[t[0] % 64])
        obs, rewards, dones, infos = venv.step_wait()
        t[0] += 1
        h.update(obs.tobytes() + rewards.tobytes() + dones.tobytes())
        for info in infos:
            if info:
                h.update(info["terminal_observation"].tobytes())
                h.update(repr(info["outcome"]).encode())

    return step, h.hexdigest


def best_time(step: Callable[[], Any], steps: int) -> float:
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    return (time.perf_counter() - t0) / steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--copies", type=int, nargs="+", default=[8, 128])
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--steps", type=int, default=400, help="steps per timed repetition")
    ap.add_argument("--ref", default=REF, help="commit of the reference code")
    args = ap.parse_args()
    one_blas_thread()  # as the trainer does while it trains (spwrap.threads)
    ref_core, ref_venv, ref_policy = load_reference(args.ref)
    sides = {
        "ref": (ref_core.BatchedArena, ref_venv.BatchedSelfPlayVecEnv, ref_policy.FrozenPolicy),
        "new": (BatchedArena, BatchedSelfPlayVecEnv, FrozenPolicy),
    }
    print(f"# load average before: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    print(f"{'what':<14}{'B':>5}{'ref us/step':>13}{'new us/step':>13}{'speedup':>9}")
    for copies in args.copies:
        for what in ("core.step", "venv.step"):
            steppers = {}
            for side, (arena, venv, policy) in sides.items():
                if what == "core.step":
                    steppers[side] = core_stepper(arena, copies)
                else:
                    steppers[side] = venv_stepper(arena, venv, policy, copies)
            for _ in range(300):  # warm up, and the outputs must agree bit for bit
                for step, _digest in steppers.values():
                    step()
            digests = {side: digest() for side, (_, digest) in steppers.items()}
            assert digests["ref"] == digests["new"], f"{what} B={copies}: outputs differ"
            best = {side: float("inf") for side in steppers}
            for _ in range(args.reps):
                for side, (step, _) in steppers.items():
                    best[side] = min(best[side], best_time(step, args.steps))
            print(
                f"{what:<14}{copies:>5}{best['ref'] * 1e6:>13.1f}{best['new'] * 1e6:>13.1f}"
                f"{best['ref'] / best['new']:>9.2f}"
            )
    print(f"# load average after: {' '.join(f'{x:.2f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
