"""Benchmark: what preprocessing costs in a self-play rollout (issue 13).

1. Observation normalisation. A SelfPlayVecEnv over E = 8, 32 copies of ``mpe_tag`` (1 vs 1,
   random prey) is stepped plain and with the learner-side normalisation after every VecEnv
   step: ``ObsNormalization.update`` + ``normalize`` (the goal: at most 2%), that plus
   ``RewardNormalization.step`` (``algo.normalize_reward``), and SB3's own VecNormalize
   (both, for reference). The share is the normalisation's own CPU time (this thread's,
   robust on a shared machine) over the rest of the rollout's; the ratio is the env
   steps/s with over without (wall clock, noisy when other jobs run). Each with random
   learner actions (the env-only rollout, an upper bound) and with a PPO learner acting
   (its torch forward pass on one thread, as in a training rollout).
2. Frame stacking on a batched core. ``arena`` with ``frame_stack_v1`` (stack_size 4) for
   B = 32, 128 copies: a BatchedSelfPlayVecEnv over the batched core wrapped in the numpy
   ``FrameStack``, against a SelfPlayVecEnv over B ``ArenaEnv`` objects each wrapped in
   SuperSuit's ``frame_stack_v1`` (the per-copy fallback), and the batched core with vs
   without the numpy stack.

Every figure is a median of ``--reps`` interleaved measurements in this one process.

    .venv/bin/python bench/bench_preprocess.py [--seconds 1] [--reps 5]
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.vec_env import VecEnv, VecNormalize

from spwrap.builtin.sb3.register import PPOParams, make_ppo
from spwrap.env.batched.apply import apply_batched_wrappers
from spwrap.env.copies import FixedOpponents
from spwrap.env.vec.batched import BatchedSelfPlayVecEnv
from spwrap.env.vec.selfplay import SelfPlayVecEnv
from spwrap.env.wrappers import apply_wrappers, parse_wrappers
from spwrap.plugins.registry import build_registry
from spwrap.policies.frozen import RandomOpponent
from spwrap.policies.normalize import ObsNormalization, RewardNormalization
from spwrap_arena.batched import BatchedArena
from spwrap_arena.env import ArenaEnv

Step = Callable[[np.ndarray], Any]


def _actions(venv: VecEnv, n: int) -> np.ndarray:
    space: Any = venv.action_space
    rng = np.random.default_rng(0)
    return rng.uniform(space.low, space.high, (n, venv.num_envs, *space.shape)).astype(np.float32)


def measure(
    venv: VecEnv, seconds: float, post: Step | None = None, act: Step | None = None
) -> tuple[float, float]:
    """(env steps/s, the share of this thread's CPU time spent in ``post``) over about
    ``seconds`` of wall time.

    ``act(obs)`` gives the learner's actions (default: fixed random ones). CPU time
    (``time.thread_time``) is immune to the other jobs of a shared machine; the share is
    the CPU time in ``post`` over the CPU time of the rest of the loop."""
    actions = _actions(venv, 16)
    obs: Any = venv.reset()
    n, own, t0, cpu0 = 0, 0.0, time.perf_counter(), time.thread_time()
    while time.perf_counter() - t0 < seconds:
        for a in actions:
            out: Any = venv.step(a if act is None else act(obs))
            obs = out[0]
            if post is not None:
                t1 = time.thread_time()
                post(out)
                own += time.thread_time() - t1
        n += len(actions)
    copies = getattr(venv, "B", None) or len(getattr(venv, "matches", [])) or venv.num_envs
    rate = n * copies / (time.perf_counter() - t0)
    return rate, own / (time.thread_time() - cpu0 - own)


def normalisation(seconds: float, reps: int) -> None:
    pack = build_registry().env_pack("mpe_tag")
    params = pack.params({})
    make = lambda: pack.make_env(params)  # noqa: E731
    probe = make()
    teams = pack.team_spec(params).resolve(probe.possible_agents)
    prey = RandomOpponent(probe.action_space("agent_0"), seed=0)
    print("normalisation, mpe_tag SelfPlayVecEnv (learner: predator); own CPU time per step")
    print("over the rest of the rollout's, and the with/without env steps/s ratio")
    print(
        f"{'E':>4} {'learner':>8} {'plain steps/s':>14} {'obs share':>10} {'obs ratio':>10}"
        f" {'obs+reward share':>17} {'SB3 VecNormalize share':>23}"
    )
    for e in (8, 32):
        venv = SelfPlayVecEnv([make] * e, teams, "predator", FixedOpponents({"prey": prey}))
        model = make_ppo(venv, PPOParams(), seed=0)
        for learner in ("random", "PPO"):

            def act(obs: np.ndarray) -> np.ndarray:
                return model.model.predict(obs, deterministic=False)[0]

            how = act if learner == "PPO" else None
            got: dict[str, list[float]] = {k: [] for k in ("plain", "obs", "ratio", "both", "sb3")}
            measure(venv, seconds / 4, act=how)  # warm up
            for _ in range(reps):
                obs_n = ObsNormalization(tuple(venv.observation_space.shape or ()))
                ret_n = RewardNormalization(venv.num_envs, gamma=0.95)

                def obs_only(out: Any) -> None:
                    obs_n.update(out[0])
                    obs_n.normalize(out[0])

                def both(out: Any) -> None:
                    obs_only(out)
                    ret_n.step(out[1], out[2])

                plain, _ = measure(venv, seconds, act=how)
                rate, own = measure(venv, seconds, obs_only, act=how)
                got["plain"].append(plain)
                got["obs"].append(own)
                got["ratio"].append(rate / plain)
                got["both"].append(measure(venv, seconds, both, act=how)[1])
                vn = VecNormalize(venv, gamma=0.95)
                outer, inner = Timed(vn, "step_wait"), Timed(venv, "step_wait")
                cpu0 = time.thread_time()
                measure(vn, seconds, act=how)
                sb3_own = outer.seconds - inner.seconds
                got["sb3"].append(sb3_own / (time.thread_time() - cpu0 - sb3_own))
                inner.remove()
            m = {k: float(np.median(v)) for k, v in got.items()}
            print(
                f"{e:>4} {learner:>8} {m['plain']:>14,.0f} {m['obs']:>10.2%} {m['ratio']:>10.3f}"
                f" {m['both']:>17.2%} {m['sb3']:>23.2%}"
            )
        venv.close()


class Timed:
    """CPU seconds spent inside ``obj.<name>`` (an instance attribute shadows the method)."""

    def __init__(self, obj: Any, name: str) -> None:
        self.seconds, inner = 0.0, getattr(obj, name)

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = time.thread_time()
            try:
                return inner(*args, **kwargs)
            finally:
                self.seconds += time.thread_time() - t0

        setattr(obj, name, timed)
        self._obj, self._name = obj, name

    def remove(self) -> None:
        """Take the timer off again (the class's method shows through)."""
        delattr(self._obj, self._name)


def arena_core(b: int) -> Any:
    """A BatchedArena (typed Any: mypy reads the BatchedEnv protocol's spaces as invariant)."""
    return BatchedArena(b)


def stack_share(
    venv: VecEnv, outer: list[Timed], inner: list[Timed], seconds: float
) -> tuple[float, float]:
    """The stacking's own CPU time (outer step minus the env's step): its share of the rest
    of the rollout's CPU time, and microseconds per env step (copies x steps)."""
    cpu0, t0 = time.thread_time(), time.perf_counter()
    rate, _ = measure(venv, seconds)
    total, wall = time.thread_time() - cpu0, time.perf_counter() - t0
    own = sum(t.seconds for t in outer) - sum(t.seconds for t in inner)
    return own / (total - own), own / (rate * wall) * 1e6


def frame_stacking(seconds: float, reps: int) -> None:
    specs = parse_wrappers("frame_stack_v1:stack_size=4")
    teams = {"predator": ["predator_0"], "prey": ["prey_0"]}
    prey = RandomOpponent(ArenaEnv().action_space("prey_0"), seed=0)
    pool = FixedOpponents({"prey": prey})
    print("\nframe_stack_v1 (stack_size 4), arena: numpy on the batched core vs SuperSuit per copy")
    print(
        f"{'B':>4} {'batched+stack':>14} {'per-copy+SuperSuit':>19} {'speed-up':>9}"
        f" {'numpy stack share':>18} {'SuperSuit share':>16} {'us/env step numpy':>18}"
        f" {'SuperSuit':>10}"
    )
    for b in (32, 128):
        rates: dict[str, list[float]] = {"stack": [], "supersuit": []}
        shares: dict[str, list[tuple[float, float]]] = {"stack": [], "supersuit": []}
        for _ in range(reps):
            core: Any = apply_batched_wrappers(arena_core(b), specs)
            stacked = BatchedSelfPlayVecEnv(core, teams, "predator", pool)
            per_copy = SelfPlayVecEnv(
                [lambda: apply_wrappers(ArenaEnv(), specs)] * b, teams, "predator", pool
            )
            rates["stack"].append(measure(stacked, seconds)[0])
            rates["supersuit"].append(measure(per_copy, seconds)[0])
            wrapped = [m.env for m in per_copy.matches]
            shares["stack"].append(
                stack_share(
                    stacked,
                    [Timed(core, "step")],
                    [Timed(core.env, "step")],
                    seconds,
                )
            )
            shares["supersuit"].append(
                stack_share(
                    per_copy,
                    [Timed(w, "step") for w in wrapped],
                    [Timed(w.env, "step") for w in wrapped],
                    seconds,
                )
            )
        st, ss = (float(np.median(rates[k])) for k in ("stack", "supersuit"))
        (sh, us), (sss, uss) = (np.median(shares[k], axis=0) for k in ("stack", "supersuit"))
        print(
            f"{b:>4} {st:>14,.0f} {ss:>19,.0f} {st / ss:>8.1f}x {sh:>18.2%} {sss:>16.2%}"
            f" {us:>18.2f} {uss:>10.2f}"
        )


def main() -> None:
    torch.set_num_threads(1)  # the learner's forward pass runs in this thread (thread_time)
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=1.0, help="per measurement")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--only", choices=("normalisation", "stacking"), default=None)
    args = ap.parse_args()
    if args.only != "stacking":
        normalisation(args.seconds, args.reps)
    if args.only != "normalisation":
        frame_stacking(args.seconds, args.reps)


if __name__ == "__main__":
    main()
