"""A real ``spwrap run`` killed with SIGKILL at random moments, resumed each time, ends as
the same run as one never interrupted: every committed version keeps its hash."""

from __future__ import annotations

import random
import signal
import sqlite3
import subprocess
import sys
import time

import pytest

from spwrap import api

ARGS = ["env=toy", "rounds=5", "steps_per_round=256", "algo.n_epochs=2", "seed=3"]
FACTS = {
    "versions": "SELECT id, sha256 FROM versions ORDER BY id",
    "phases": "SELECT seq, round, team, population FROM phases ORDER BY seq",
    "episodes": "SELECT round, team, learner_version, opponents, winner, length, timesteps "
    "FROM episodes ORDER BY id",
    "picks": "SELECT round, team, learner_version, opponent_team, opponent_version "
    "FROM picks ORDER BY id",
}


def facts(run_dir) -> dict[str, list[tuple]]:
    conn = sqlite3.connect(f"file:{run_dir / 'run.db'}?mode=ro", uri=True, timeout=10)
    try:
        return {k: conn.execute(q).fetchall() for k, q in FACTS.items()}
    finally:
        conn.close()


def _committed(run_dir) -> int:
    try:
        conn = sqlite3.connect(f"file:{run_dir / 'run.db'}?mode=ro", uri=True, timeout=1)
        try:
            return conn.execute("SELECT count(*) FROM phases").fetchone()[0]
        finally:
            conn.close()
    except sqlite3.Error:
        return -1


@pytest.mark.slow
def test_kill_9_at_random_moments_then_resume_equals_an_uninterrupted_run(tmp_path):
    ref = tmp_path / "ref"
    api.run([*ARGS, f"run_dir={ref}"])
    want = facts(ref)
    n_phases = len(want["phases"])
    ref_hash = dict(want["versions"])

    run_dir = tmp_path / "killed"
    rng = random.Random(7)
    kills = 0
    for attempt in range(12):
        cmd = (
            ["run", "-q", *ARGS, f"run_dir={run_dir}"]
            if attempt == 0
            else ["resume", "-q", str(run_dir)]
        )
        proc = subprocess.Popen(
            [sys.executable, "-m", "spwrap.cli", *cmd],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        if attempt == 0:  # before its first phase: as soon as the run exists
            while not (run_dir / "run.db").exists() and proc.poll() is None:
                time.sleep(0.005)
        else:
            before = _committed(run_dir)
            deadline = time.time() + 60
            while _committed(run_dir) == before and proc.poll() is None and time.time() < deadline:
                time.sleep(0.01)
            time.sleep(rng.uniform(0.0, 0.6))  # somewhere inside a phase, or between two
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            kills += 1
        _, err = proc.communicate(timeout=120)
        assert proc.returncode in (0, -signal.SIGKILL), err
        if attempt == 0:
            assert _committed(run_dir) <= 0, "killed after a committed phase, not before"
        got = facts(run_dir) if (run_dir / "run.db").exists() else {"versions": []}
        committed_ids = {
            v for (v,) in sqlite3.connect(run_dir / "run.db").execute("SELECT id FROM versions")
        }
        for vid, sha in got["versions"]:  # versions of committed phases keep their hash
            if vid in committed_ids:
                assert ref_hash.get(vid) in (sha, None)
        if proc.returncode == 0:
            break
    else:
        res = subprocess.run(
            [sys.executable, "-m", "spwrap.cli", "resume", "-q", str(run_dir)],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert res.returncode == 0, res.stderr
    assert kills >= 3
    final = facts(run_dir)
    assert len(final["phases"]) == n_phases
    assert final == want
