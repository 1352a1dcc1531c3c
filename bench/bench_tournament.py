"""Benchmark: master tournament throughput against a raw batched rollout of the same work.

Run as ``.venv/bin/python bench/bench_tournament.py [--env toy|arena|mpe_tag] [--copies 64]``.
It trains a tiny run (``--rounds`` rounds, so ``rounds + 1`` versions a team), then times

- ``tournament``: :func:`spwrap.evaluation.tournament.run_tournament` with an empty match
  cache (EnvCopy bookkeeping, outcome rule, rows written to run.db);
- ``raw``: the same episodes (same version pairs, seeds, env copies, deterministic policies
  preloaded) as a bare loop: ``env.reset``/``env.step`` and one ``act()`` per distinct
  policy per step, nothing else.

With ``--env toy`` and no ``--env-arg``, the toy env gets random starts on a longer line
(``env.randomize=true env.size=30 env.max_cycles=100``): its default episodes are 6 identical
steps, too short to measure stepping rather than set-up.

Both run in this one process, one after the other, ``--repeat`` times (best time kept); the
ratio tournament/raw is the overhead figure (target: 0.7 or more). Loading the versions from
the archive (hash check, safetensors) is a one-off cost per version, the same for both, and
is timed separately: both loops use the archive's in-memory policies.
"""

from __future__ import annotations

import argparse
import platform
import tempfile
import time
import warnings
from collections import deque
from pathlib import Path

import numpy as np

from spwrap import api
from spwrap.evaluation.engine import EvalRun
from spwrap.evaluation.options import TournamentOptions
from spwrap.evaluation.tournament import picked_players, run_tournament


def raw_rollout(run: EvalRun, pairs: list[tuple], episodes: int, seed: int, copies: int) -> int:
    """Play every (pred, prey) pair ``episodes`` times in ``copies`` env copies; env steps."""
    teams = run.env.teams
    team_of = {a: t for t, ags in teams.items() for a in ags}
    policies = {p.version: run.archive.policy(p.version) for pair in pairs for p in pair}
    queue = deque((pair, k) for pair in pairs for k in range(episodes))
    envs = [run.env.make_env() for _ in range(min(copies, len(queue)))]
    obs: list[dict | None] = [None] * len(envs)
    who: list[dict | None] = [None] * len(envs)
    steps = 0

    def start(c: int) -> None:
        if not queue:
            obs[c] = None
            return
        pair, k = queue.popleft()
        obs[c], _ = envs[c].reset(seed=seed + k)
        who[c] = {p.team: policies[p.version] for p in pair}

    for c in range(len(envs)):
        start(c)
    while any(o is not None for o in obs):
        groups: dict[int, tuple] = {}
        for c, env in enumerate(envs):
            if obs[c] is None:
                continue
            players = who[c]
            assert players is not None  # set with obs[c]
            for a in env.agents:
                pol = players[team_of[a]]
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
    return steps


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="toy", help="env pack (toy, arena, mpe_tag)")
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--copies", type=int, default=64, help="env copies stepped together")
    ap.add_argument("--episodes", type=int, default=3, help="episodes a cell")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument(
        "--env-arg",
        action="append",
        default=[],
        help="extra env.KEY=VALUE settings, e.g. env.max_cycles=200",
    )
    args = ap.parse_args()
    if args.env == "toy" and not args.env_arg:
        args.env_arg = ["env.randomize=true", "env.size=30", "env.max_cycles=100"]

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
        opts = TournamentOptions(every=1, episodes=args.episodes, n_envs=args.copies)
        best_t, best_r = float("inf"), float("inf")
        with EvalRun(run_dir) as run:
            ta, tb = run.teams[:2]
            picks = {t: [g[0] for g in picked_players(run, t, 1)] for t in (ta, tb)}
            pairs = [(a, b) for a in picks[ta] for b in picks[tb]]
            t0 = time.perf_counter()
            for p in picks[ta] + picks[tb]:
                run.archive.policy(p.version)
            t_load = time.perf_counter() - t0
            for _ in range(args.repeat):
                run.store.conn.execute("DELETE FROM matches")
                t0 = time.perf_counter()
                res = run_tournament(run, opts)
                t_tour = time.perf_counter() - t0
                assert res.played == len(pairs) * args.episodes and res.cached == 0
                steps_t = res.env_steps
                t0 = time.perf_counter()
                steps_r = raw_rollout(run, pairs, args.episodes, opts.seed, args.copies)
                t_raw = time.perf_counter() - t0
                assert steps_r == steps_t, (steps_r, steps_t)
                best_t, best_r = min(best_t, t_tour), min(best_r, t_raw)
    sps_t, sps_r = steps_t / best_t, steps_r / best_r
    print(
        f"# {platform.processor() or platform.machine()}, python {platform.python_version()}, "
        f"env={args.env} {' '.join(args.env_arg)}, {len(pairs)} cells x {args.episodes} episodes, "
        f"{steps_t} env steps, {args.copies} copies"
    )
    print(f"{'':<12}{'env steps/s':>14}{'seconds':>10}")
    print(f"{'tournament':<12}{sps_t:>14,.0f}{best_t:>10.3f}")
    print(f"{'raw':<12}{sps_r:>14,.0f}{best_r:>10.3f}")
    print(
        f"loading {len(picks[ta]) + len(picks[tb])} versions from the archive: "
        f"{t_load:.3f} s (once per version, not in either figure)"
    )
    print(f"ratio tournament/raw: {sps_t / sps_r:.2f} (target >= 0.7)")


if __name__ == "__main__":
    main()
