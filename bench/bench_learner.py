"""Benchmark: ``ppo_jax`` against SB3's ``ppo``, the update alone and a whole training run.

Both in this one process, one thread each (torch's and XLA's, the run's ``threads=1``;
numpy's BLAS at one thread as the trainer keeps it):

1. **The update** of one rollout on the thesis' nets and batch: 64x64 tanh MLPs, the
   arena's observations (24) and actions (2, Box), ``n_steps`` 2048 x 8 env slots, batch
   128, 15 epochs: 1,920 minibatches. ``ppo``: SB3's ``PPO.train`` on a filled rollout
   buffer; ``ppo_jax``: its jitted update (GAE, every epoch and minibatch in one call),
   timed after it is compiled (the compile is printed apart). Printed: ms per minibatch of
   each (best of ``--reps``) and the ratio.
2. **End to end**: training timesteps per second of a thesis-settings arena run
   (``env=arena n_envs=8``, PPO's thesis defaults, ``steps_per_round`` 16,384 = one
   rollout a phase, ``--rounds`` rounds, both teams), through ``spwrap.api.run``, each
   algorithm once cold (the run as a user starts it: JAX compiles its update in the first
   phase) and ``--reps`` times warm (compiled by the cold run; alternating, the best
   counts). Printed: timesteps/s and the ratios.

The load average is printed before and after: on a machine where other jobs run (load > 1
on these 2 cores) the figures are provisional.

    .venv/bin/python bench/bench_learner.py [--reps 2] [--rounds 2] [--tiny]

``--tiny``: the same at a toy size (seconds), for the slow test that keeps it running.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any, cast

from spwrap_jax import xla

xla.set_threads(1)  # before JAX is imported: one XLA thread, as a run's threads=1

import numpy as np  # noqa: E402
import torch as th  # noqa: E402

from spwrap import api  # noqa: E402
from spwrap.threads import one_blas_thread  # noqa: E402

OBS, ACT, HIDDEN = 24, 2, [64, 64]


def _venv(n_envs: int) -> Any:
    """A VecEnv with the arena's spaces (the update never steps it)."""
    from spwrap.env.copies import FixedOpponents
    from spwrap.env.vec.batched import BatchedSelfPlayVecEnv
    from spwrap.plugins.envpack import BatchedEnv
    from spwrap.policies import RandomOpponent
    from spwrap_arena.batched import BatchedArena

    core = cast(BatchedEnv, BatchedArena(n_envs))  # its spaces are Boxes: a BatchedEnv
    opp = RandomOpponent(core.action_space, seed=0)
    return BatchedSelfPlayVecEnv(
        core,
        {"predator": ["predator_*"], "prey": ["prey_*"]},
        "prey",
        FixedOpponents({"predator": opp}),
    )


def _rollout(n_steps: int, n_envs: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    shape = (n_steps, n_envs)
    return {
        "obs": rng.uniform(0, 1, (*shape, OBS)).astype(np.float32),
        "actions": rng.normal(0, 1, (*shape, ACT)).astype(np.float32),
        "log_probs": rng.normal(-2, 0.5, shape).astype(np.float32),
        "values": rng.normal(0, 1, shape).astype(np.float32),
        "rewards": rng.normal(0, 1, shape).astype(np.float32),
        "episode_starts": (rng.uniform(0, 1, shape) < 0.01).astype(np.float32),
        "last_values": rng.normal(0, 1, n_envs).astype(np.float32),
        "last_dones": np.zeros(n_envs, np.float32),
    }


def bench_sb3_update(n_steps: int, n_envs: int, epochs: int, reps: int) -> float:
    """Seconds of one ``PPO.train`` on a filled buffer (best of ``reps``)."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.logger import Logger

    from spwrap.builtin.sb3.register import PPOParams, make_ppo

    params = PPOParams(n_steps=n_steps, n_epochs=epochs, net_arch=HIDDEN)
    model = cast(PPO, make_ppo(_venv(n_envs), params, seed=0).model)
    model.set_logger(Logger(None, []))
    data = _rollout(n_steps, n_envs)
    buf = model.rollout_buffer
    buf.reset()
    for t in range(n_steps):
        buf.add(
            data["obs"][t],
            data["actions"][t],
            data["rewards"][t],
            data["episode_starts"][t],
            th.from_numpy(data["values"][t]),
            th.from_numpy(data["log_probs"][t]),
        )
    buf.compute_returns_and_advantage(th.from_numpy(data["last_values"]), data["last_dones"])
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        model.train()
        best = min(best, time.perf_counter() - t0)
    return best


def bench_jax_update(n_steps: int, n_envs: int, epochs: int, reps: int) -> tuple[float, float]:
    """``(compile seconds, seconds of one jitted update, best of reps)``."""
    from spwrap_jax.plugin import PPO_JAX, PPOJaxParams
    from spwrap_jax.ppo import Rollout
    from spwrap_jax.runtime import jax, jnp

    params = PPOJaxParams(n_steps=n_steps, n_epochs=epochs, net_arch=HIDDEN)
    learner: Any = PPO_JAX.make_learner(_venv(n_envs), params, 0)
    rollout = Rollout(**{k: jnp.asarray(v) for k, v in _rollout(n_steps, n_envs).items()})
    args = (learner.params_tree, learner.opt_state, jax.random.key(0), rollout)
    t0 = time.perf_counter()
    compiled = learner._update.lower(*args).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(*args))  # the first call's allocations
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        best = min(best, time.perf_counter() - t0)
    return compile_s, best


def bench_run(algo: str, rounds: int, steps: int, extra: list[str], root: Path) -> float:
    """Training timesteps per second of one arena run (every team, every round)."""
    run_dir = root / f"{algo}-{time.monotonic_ns()}"
    args = [
        "env=arena",
        f"algo={algo}",
        "n_envs=8",
        f"rounds={rounds}",
        f"steps_per_round={steps}",
        "threads=1",
        "seed=0",
        *extra,
        f"run_dir={run_dir}",
    ]
    t0 = time.perf_counter()
    summary = api.run(args)
    seconds = time.perf_counter() - t0
    shutil.rmtree(run_dir, ignore_errors=True)
    assert summary["teams"]["prey"]["versions"] == rounds + 1
    return 2 * rounds * steps / seconds  # one whole rollout a phase: no step past the round


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--tiny", action="store_true", help="a toy size, for the slow test")
    args = ap.parse_args()
    th.set_num_threads(1)
    one_blas_thread()
    if args.tiny:
        n_steps, n_envs, epochs, reps = 64, 2, 2, 1
        rounds, steps, extra = 1, 512, ["env.max_cycles=50", "algo.n_steps=64"]
    else:
        n_steps, n_envs, epochs, reps = 2048, 8, 15, args.reps
        rounds, steps, extra = args.rounds, 2048 * 8, []
    n_mb = epochs * -(-n_steps * n_envs // 128)
    load0 = os.getloadavg()
    print(f"load average before: {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}")
    print(
        f"update: n_steps {n_steps} x {n_envs} slots, batch 128, {epochs} epochs "
        f"({n_mb} minibatches), MLP {HIDDEN} tanh, obs {OBS}, act {ACT}"
    )
    sb3 = bench_sb3_update(n_steps, n_envs, epochs, reps)
    compile_s, jx = bench_jax_update(n_steps, n_envs, epochs, reps)
    print(f"  ppo      {1e3 * sb3 / n_mb:8.3f} ms per minibatch ({sb3:.2f} s per update)")
    print(f"  ppo_jax  {1e3 * jx / n_mb:8.3f} ms per minibatch ({jx:.3f} s per update)")
    print(f"  update ratio ppo_jax/ppo: {sb3 / jx:.2f}x; ppo_jax compile {compile_s:.2f} s")
    print(f"end to end: arena, n_envs 8, {rounds} round(s) x {steps} steps x 2 teams")
    with tempfile.TemporaryDirectory(prefix="spwrap-bench-learner-") as tmp:
        root = Path(tmp)
        rates = {}
        for algo in ("ppo", "ppo_jax"):
            rates[f"{algo} cold"] = bench_run(algo, rounds, steps, extra, root)
        for _ in range(reps):  # alternating, the best of each: the load of a shared machine
            for algo in ("ppo", "ppo_jax"):
                rate = bench_run(algo, rounds, steps, extra, root)
                rates[f"{algo} warm"] = max(rates.get(f"{algo} warm", 0.0), rate)
    for name, rate in rates.items():
        print(f"  {name:13s} {rate:10,.0f} timesteps/s")
    print(
        f"  end to end ratio ppo_jax/ppo: warm {rates['ppo_jax warm'] / rates['ppo warm']:.2f}x, "
        f"cold {rates['ppo_jax cold'] / rates['ppo cold']:.2f}x"
    )
    load1 = os.getloadavg()
    print(f"load average after: {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")


if __name__ == "__main__":
    main()
