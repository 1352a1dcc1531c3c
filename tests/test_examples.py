"""Examples run as users run them: in a subprocess, with tiny budgets."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_own_env_example():
    res = subprocess.run(
        [
            sys.executable,
            str(ROOT / "examples" / "own_env.py"),
            "--rounds",
            "1",
            "--steps",
            "128",
            "--n-envs",
            "2",
            "--max-cycles",
            "25",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    assert "round 0 predator: mean return" in res.stdout
    assert "round 0 prey: mean return" in res.stdout
