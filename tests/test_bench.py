"""Every script in ``bench/`` runs at a tiny size (slow suite): a move inside the package or
a changed signature fails here, not the next time someone measures. The numbers are not
checked (speed is measured by running the scripts, never asserted); each run must end
cleanly and print its table."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: script -> (its smallest arguments, a line of the table it prints)
TINY = {
    "bench_arena.py": (["--seconds", "0.05", "--copies", "4"], "env steps/s"),
    "bench_bots.py": (["--packs", "arena,mpe_tag", "--episodes", "1"], "| predator \\ prey |"),
    "bench_check_finite.py": (["--steps", "4", "--reps", "1", "--tiny"], "on/off median"),
    "bench_drones.py": (["--steps", "20", "--repeats", "1"], "raw pybullet"),
    "bench_eval_batched.py": (
        ["--rounds", "1", "--episodes", "1", "--copies", "2", "--max-cycles", "20"],
        "ratio batched/per-copy",
    ),
    "bench_gauntlet.py": (
        ["--rounds", "1", "--copies", "2", "--episodes", "1", "--repeat", "1"],
        "env steps/s",
    ),
    "bench_onnx.py": (["--steps", "20", "--repeat", "1"], "onnx/frozen"),
    "bench_populations.py": (
        ["--rounds", "1", "--steps", "64", "--n-envs", "2", "--workers", "2", "--reps", "1"],
        "same run",
    ),
    "bench_preprocess.py": (["--seconds", "0.05", "--reps", "1"], "plain steps/s"),
    "bench_selfplay.py": (["--seconds", "0.05", "--reps", "1", "--tiny"], "frozen/random"),
    "bench_sweep.py": (
        ["--rounds", "1", "--steps", "64", "--tiny", "--cases", "sequential,local"],
        "local max_parallel=2 vs sequential",
    ),
    "bench_tournament.py": (
        ["--rounds", "1", "--copies", "2", "--episodes", "1", "--repeat", "1"],
        "env steps/s",
    ),
    "bench_train.py": (["--steps", "64", "--reps", "1", "--tiny"], "batched/per-copy"),
    "bench_learner.py": (["--tiny"], "end to end ratio ppo_jax/ppo"),
    "bench_arena_step.py": (["--copies", "2", "--reps", "1", "--steps", "5"], "speedup"),
    "bench_mpe_step.py": (
        ["--copies", "2", "--steps", "20", "--reps", "1", "--train-steps", "64"],
        "end to end ratio batched/per-copy",
    ),
}


def test_every_script_has_a_tiny_run():
    assert sorted(TINY) == sorted(p.name for p in (ROOT / "bench").glob("bench_*.py"))


@pytest.mark.slow
@pytest.mark.parametrize("script", sorted(TINY))
def test_the_script_runs_at_a_tiny_size(script, tmp_path):
    args, expected = TINY[script]
    proc = subprocess.run(
        [sys.executable, str(ROOT / "bench" / script), *args],
        cwd=tmp_path,  # a script writes nothing into the repository
        env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    assert expected in proc.stdout, proc.stdout[-2000:]
