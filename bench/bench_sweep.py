"""Benchmark: a sweep's wall time, in parallel against one run after another, and on Ray.

The same 4-run grid (``arena``, ``sampler=uniform,latest seed=0,1``; by default 2 rounds
of 4,096 steps, a run is several seconds of real training) is swept, each time into a fresh
folder, from this one process (the driver):

- ``sequential``: ``max_parallel=1`` with the sweep's one torch thread per run: the same
  runs, bit for bit, one at a time;
- ``sequential, 2 threads``: ``max_parallel=1 threads=2``, a run gets every core (other
  bits; what a user running ``spwrap run`` four times would get on two cores);
- ``local``: ``max_parallel=2`` (target: >= 1.7x faster than sequential on 2 cores);
- ``ray``: ``executor=ray``, a local Ray of 2 CPUs started by the sweep, its start-up
  included (target: at most 15% slower than local).

Wall time, since it is what a sweep is for; on a shared machine it is noisy, so each case
runs ``--reps`` times and the fastest is kept. Every case ends with the same archives as
``local`` (checked) except ``threads=2``.

    .venv/bin/python bench/bench_sweep.py [--rounds 2] [--steps 4096] [--reps 1]
"""

from __future__ import annotations

import argparse
import sqlite3
import tempfile
import time
from pathlib import Path

from spwrap import api


def archive(sweep_dir: Path) -> dict[str, list[tuple]]:
    out = {}
    for run in sorted(p for p in sweep_dir.iterdir() if (p / "run.db").is_file()):
        conn = sqlite3.connect(run / "run.db")
        out[run.name] = conn.execute("SELECT id, sha256 FROM versions ORDER BY id").fetchall()
        conn.close()
    return out


def sweep(root: Path, label: str, args: list[str]) -> tuple[float, dict[str, list[tuple]]]:
    d = root / label.replace(" ", "-").replace(",", "")
    t0 = time.perf_counter()
    res = api.sweep([*args, f"sweep_dir={d}"])
    wall = time.perf_counter() - t0
    bad = [(r.name, r.error) for r in res.rows if r.status != "done"]
    assert not bad, bad
    return wall, archive(d)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--steps", type=int, default=4096)
    ap.add_argument("--reps", type=int, default=1)
    ap.add_argument(
        "--cases",
        default="sequential,sequential 2 threads,local,ray",
        help="which cases, comma-separated",
    )
    ap.add_argument("--tiny", action="store_true", help="2 runs (seed=0 only): a smoke run")
    a = ap.parse_args()
    grid = [
        "env=arena",
        "sampler=uniform,latest",
        "seed=0" if a.tiny else "seed=0,1",
        f"rounds={a.rounds}",
        f"steps_per_round={a.steps}",
        "crosstest=false",
    ]
    cases = {
        "sequential": ["max_parallel=1"],
        "sequential, 2 threads": ["max_parallel=1", "threads=2"],
        "local": ["executor=local", "max_parallel=2"],
        "ray": ["executor=ray", "max_parallel=2", "ray.num_cpus=2"],
    }
    chosen = {c.strip() for c in a.cases.split(",")}
    cases = {k: v for k, v in cases.items() if k.replace(",", "") in chosen}
    walls: dict[str, float] = {}
    bits: dict[str, dict[str, list[tuple]]] = {}
    with tempfile.TemporaryDirectory(prefix="bench_sweep-") as tmp:
        for rep in range(a.reps):
            for label, extra in cases.items():
                wall, bits[label] = sweep(Path(tmp) / str(rep), label, [*grid, *extra])
                walls[label] = min(walls.get(label, float("inf")), wall)
                print(f"  {label:<22} {wall:6.1f} s", flush=True)
    for label in ("sequential", "ray"):
        if label in bits and "local" in bits:
            assert bits[label] == bits["local"], f"{label} trained other bits than local"
    print(
        f"{2 if a.tiny else 4} runs of arena, {a.rounds} rounds x {a.steps} steps "
        f"(fastest of {a.reps}):"
    )
    for label, wall in walls.items():
        print(f"  {label:<22} {wall:6.1f} s")
    if "local" not in walls:
        return
    for label, target in (("sequential", " (target >= 1.7)"), ("sequential, 2 threads", "")):
        if label in walls:
            print(
                f"local max_parallel=2 vs {label + ':':<22} "
                f"{walls[label] / walls['local']:.2f}x{target}"
            )
    if "ray" in walls:
        print(f"ray vs local:{'':<24} {walls['ray'] / walls['local']:.2f} (target <= 1.15)")


if __name__ == "__main__":
    main()
