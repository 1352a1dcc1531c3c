"""Examples run as users run them: in a subprocess, with tiny budgets."""

from __future__ import annotations

import json
import os
import sqlite3
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run_example(name: str, *args: str) -> subprocess.CompletedProcess[str]:
    res = subprocess.run(
        [sys.executable, str(ROOT / "examples" / name), *args],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    return res


def versions(run_dir: Path) -> list[tuple[str, int, str]]:
    conn = sqlite3.connect(run_dir / "run.db")
    try:
        rows = conn.execute("SELECT team, round, metrics FROM versions ORDER BY team, idx")
        return [(t, r, json.loads(m)["algo"]) for t, r, m in rows]
    finally:
        conn.close()


@pytest.mark.slow
def test_own_env_example(tmp_path):
    run = tmp_path / "own_env"
    res = run_example(
        "own_env.py",
        *("--rounds", "1", "--steps", "128", "--save-every", "64", "--n-envs", "2"),
        *("--max-cycles", "25", "--run-dir", str(run)),
    )
    assert "round 0 predator: added predator-p0-v0001, predator-p0-v0002" in res.stdout
    assert "round 0 prey: added prey-p0-v0001, prey-p0-v0002" in res.stdout
    assert versions(run) == [
        (team, rnd, "ppo") for team in ("predator", "prey") for rnd in (-1, 0, 0)
    ]


@pytest.mark.slow
def test_two_algos_example(tmp_path):
    run = tmp_path / "two_algos"
    res = run_example(
        "two_algos.py",
        *("--rounds", "1", "--steps", "128", "--n-envs", "2", "--max-cycles", "25"),
        *("--episodes", "1", "--run-dir", str(run)),
    )
    assert "round 0 predator (PPO): win rate" in res.stdout
    assert "round 0 prey (SAC): win rate" in res.stdout
    assert "tournament progress score" in res.stdout
    assert versions(run) == [
        ("predator", -1, "ppo"),
        ("predator", 0, "ppo"),
        ("prey", -1, "sac"),
        ("prey", 0, "sac"),
    ]
    assert (run / "evaluation" / "tournament.json").is_file()


@pytest.mark.slow
def test_the_readme_demo_trains_and_shows_its_first_and_last_versions_in_the_gauntlet(
    tmp_path,
):
    run = tmp_path / "demo"
    res = subprocess.run(
        [
            "bash",
            str(ROOT / "scripts" / "demo.sh"),
            "rounds=1",
            "steps_per_round=512",
            f"run_dir={run}",
        ],
        capture_output=True,
        text=True,
        timeout=600,
        env=dict(os.environ, COLUMNS="400"),  # rich wraps piped output at 80 columns
    )
    assert res.returncode == 0, res.stderr
    out = res.stdout
    assert f"run: {run}" in out and "1 rounds, 4 versions" in out
    for team, bot in (("predator", "vs evasion"), ("prey", "vs pursuit")):
        assert f"{team} win rate against the" in out
        assert "vs random" in out and bot in out
    assert "v0 init" in out and "v1 r0" in out  # the first and the last version
    assert (run / "evaluation" / "gauntlet.json").is_file()


def test_deploy_onnx_help_has_the_whole_description_and_each_options_help():
    text = run_example("deploy_onnx.py", "--help").stdout
    assert "policy's latency per tick and the actions it sent." in text  # the last line
    flat = " ".join(text.split())
    assert "--steps STEPS control ticks to run (default: 200)" in flat
    assert "--print-modules print the top-level modules" in flat
