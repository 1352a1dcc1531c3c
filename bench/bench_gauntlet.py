"""Benchmark: gauntlet throughput against a raw batched rollout of the same policies.

Run as ``.venv/bin/python bench/bench_gauntlet.py [--env toy|arena|mpe_tag] [--copies 64]``.
It trains a tiny run (``--rounds`` rounds, so ``rounds + 1`` versions a team), then times

- ``gauntlet``: :func:`spwrap.evaluation.gauntlet.run_gauntlet` with an empty match cache
  (every version of every team against the random policy and each scripted bot of the
  pack: EnvCopy bookkeeping, outcome rule, references made per episode, rows written to
  run.db);
- ``raw``: the same episodes (same matches, seeds, env copies, deterministic versions
  preloaded, a random policy seeded per episode, one shared deterministic bot) as a bare
  loop: ``env.reset``/``env.step`` and one ``act()`` per distinct policy per step.

With ``--env toy`` and no ``--env-arg``, the toy env gets a longer line
(``env.size=30 env.max_cycles=100``): its default episodes are a few steps, too short to
measure stepping rather than set-up. The gauntlet plays with the evaluation defaults
(``env.randomize=true`` where the pack has it), and so does the raw loop.

Both run in this one process, one after the other, ``--repeat`` times (best time kept); the
ratio gauntlet/raw is the overhead figure (target: 0.7 or more, as the tournament's).
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
import warnings
from collections import deque
from collections.abc import Callable
from pathlib import Path

import numpy as np

from spwrap import api
from spwrap.evaluation.engine.evalrun import EvalRun
from spwrap.evaluation.engine.match_types import MatchSpec, Player
from spwrap.evaluation.engine.references import RandomPolicy
from spwrap.evaluation.gauntlet import gauntlet_specs, run_gauntlet
from spwrap.evaluation.options import GauntletOptions
from spwrap.evaluation.scoring import IdenticalEpisodes
from spwrap.plugins.envpack import Opponent


def raw_rollout(run: EvalRun, specs: list[MatchSpec], copies: int) -> int:
    """Play every episode of ``specs`` in ``copies`` env copies, bare; return env steps."""
    team_of = {a: t for t, ags in run.env.teams.items() for a in ags}
    bots: dict[tuple[str, str], Opponent] = {}

    def policy(p: Player, seed: int) -> Opponent:
        if not p.reference:
            return run.archive.policy(p.version)
        if p.reference == "random":
            return RandomPolicy(run.spaces(p.team)[1], seed)
        key = (p.team, p.reference)
        if key not in bots:
            factory = run.env.pack.scripted_opponents(run.env.params)[p.reference]
            bots[key] = factory(p.team, *run.spaces(p.team), 0)
        return bots[key]

    for s in specs:  # preload: the one-off archive cost is outside both figures
        for p in s.players:
            policy(p, 0)
    queue = deque((s, k) for s in specs for k in range(s.episodes))
    envs = [run.env.make_env() for _ in range(min(copies, len(queue)))]
    obs: list[dict | None] = [None] * len(envs)
    who: list[dict[str, Opponent]] = [{} for _ in envs]
    steps = 0

    def start(c: int, pick: Callable[[Player, int], Opponent] = policy) -> None:
        if not queue:
            obs[c] = None
            return
        s, k = queue.popleft()
        obs[c], _ = envs[c].reset(seed=s.seed + k)
        who[c] = {p.team: pick(p, s.seed + k) for p in s.players}

    for c in range(len(envs)):
        start(c)
    while any(o is not None for o in obs):
        groups: dict[int, tuple] = {}
        for c, env in enumerate(envs):
            o = obs[c]
            if o is None:
                continue
            for a in env.agents:
                pol = who[c][team_of[a]]
                groups.setdefault(id(pol), (pol, []))[1].append((c, a))
        actions: list[dict] = [{} for _ in envs]
        for pol, members in groups.values():
            acts = pol.act(np.stack([obs[c][a] for c, a in members]), deterministic=True)
            for (c, a), act in zip(members, acts):
                actions[c][a] = act
        for c, env in enumerate(envs):
            if obs[c] is None:
                continue
            o, _, _, _, _ = env.step(actions[c])
            steps += 1
            obs[c] = o
            if not env.agents:
                start(c)
    for env in envs:
        env.close()
    return steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="toy", help="env pack (toy, arena, mpe_tag)")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--copies", type=int, default=64, help="env copies stepped together")
    ap.add_argument("--episodes", type=int, default=4, help="episodes a match")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument(
        "--env-arg",
        action="append",
        default=[],
        help="extra env.KEY=VALUE settings of the run, e.g. env.max_cycles=200",
    )
    args = ap.parse_args()
    if args.env == "toy" and not args.env_arg:
        args.env_arg = ["env.size=30", "env.max_cycles=100"]

    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        overrides = [
            f"env={args.env}",
            f"rounds={args.rounds}",
            "steps_per_round=64",
            "algo.n_epochs=1",
            "algo.n_steps=64",
            "algo.batch_size=64",
            f"run_dir={run_dir}",
            *args.env_arg,
        ]
        with warnings.catch_warnings():  # tiny phases may finish no episode: fine here
            warnings.simplefilter("ignore", RuntimeWarning)
            api.run(overrides)
        opts = GauntletOptions(every=1, episodes=args.episodes, n_envs=args.copies)
        best_g, best_r = float("inf"), float("inf")
        with EvalRun(run_dir, defaults=True) as run, warnings.catch_warnings():
            warnings.simplefilter("ignore", IdenticalEpisodes)
            refs, _, cells = gauntlet_specs(run, opts)
            specs = [s for *_, s in cells]
            for _ in range(args.repeat):
                run.store.conn.execute("DELETE FROM matches")
                t0 = time.perf_counter()
                res = run_gauntlet(run, opts)
                t_g = time.perf_counter() - t0
                assert res.played == len(specs) * args.episodes and res.cached == 0
                t0 = time.perf_counter()
                steps_r = raw_rollout(run, specs, args.copies)
                t_raw = time.perf_counter() - t0
                assert steps_r == res.env_steps, (steps_r, res.env_steps)
                best_g, best_r = min(best_g, t_g), min(best_r, t_raw)
            overrides_shown = run.env.overrides
    steps = res.env_steps
    sps_g, sps_r = steps / best_g, steps / best_r
    print(
        f"# {platform.processor() or platform.machine()}, python {platform.python_version()}, "
        f"env={args.env} {' '.join(args.env_arg)} (evaluation: {overrides_shown}), "
        f"{len(specs)} matches x {args.episodes} episodes, references {', '.join(refs)}, "
        f"{steps} env steps, {args.copies} copies"
    )
    print(f"{'':<12}{'env steps/s':>14}{'seconds':>10}")
    print(f"{'gauntlet':<12}{sps_g:>14,.0f}{best_g:>10.3f}")
    print(f"{'raw':<12}{sps_r:>14,.0f}{best_r:>10.3f}")
    print(f"ratio gauntlet/raw: {sps_g / sps_r:.2f} (target >= 0.7)")


if __name__ == "__main__":
    main()
