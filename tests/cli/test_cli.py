from __future__ import annotations

import csv
import json
import os
import sqlite3
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from spwrap.cli.root import app
from spwrap_mpe.simple_tag import module_name

TAG = module_name()

runner = CliRunner()


def spwrap(*args, timeout=120):
    """Run the real command in a subprocess, as a user would."""
    return subprocess.run(
        [sys.executable, "-m", "spwrap.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "COLUMNS": "200"},
    )


def test_plugins_table_and_json():
    res = runner.invoke(app, ["plugins", "--json"])
    assert res.exit_code == 0
    data = json.loads(res.stdout)
    assert set(data) == {"samplers", "backends", "env_packs"}
    names = {i["name"] for i in data["env_packs"]}
    assert {"toy", "mpe_tag", "pettingzoo"} <= names
    assert all(set(i) == {"name", "package", "version"} for i in data["samplers"])
    res = runner.invoke(app, ["plugins"])
    assert res.exit_code == 0 and "mpe_tag" in res.stdout and "spwrap-mpe" in res.stdout


def test_plugins_json_stdout_is_pure_json():
    res = spwrap("plugins", "--json")
    assert res.returncode == 0, res.stderr
    assert "drones" in {i["name"] for i in json.loads(res.stdout)["env_packs"]}


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["env=mpe_tag", "sampler=unifrom"], "'uniform'"),
        (["env=mpe_tag", "roudns=2"], "rounds"),
        (["env=mpe_tag", "rounds=two"], "expected int"),
        (
            [
                "env=pettingzoo",
                f"env.module={TAG}",
                "teams.predator=adversary_*",
                "teams.prey=agnt_*",
            ],
            "'agnt_*' matches no agent",
        ),
    ],
)
def test_bad_input_is_one_line_exit_1_no_traceback(args, fragment):
    res = spwrap("run", *args)
    assert res.returncode == 1
    lines = [ln for ln in res.stderr.splitlines() if ln.strip() and "pybullet build" not in ln]
    assert len(lines) == 1 and lines[0].startswith("error: ") and fragment in lines[0]
    assert "Traceback" not in res.stderr + res.stdout


@pytest.mark.slow
def test_mpe_tag_run_end_to_end(tmp_path):
    run_dir = tmp_path / "mpe"
    res = spwrap(
        "run",
        "env=mpe_tag",
        "sampler=uniform",
        "rounds=2",
        "steps_per_round=2048",
        "seed=0",
        f"run_dir={run_dir}",
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    assert f"run: {run_dir}" in res.stdout and "6 versions" in res.stdout
    conn = sqlite3.connect(run_dir / "run.db")
    (n_versions,) = conn.execute("SELECT count(*) FROM versions").fetchone()
    (n_episodes,) = conn.execute("SELECT count(*) FROM episodes").fetchone()
    conn.close()
    assert n_versions == 6 and n_episodes >= 4


def test_resume_command(tmp_path):
    run_dir = tmp_path / "r"
    res = runner.invoke(
        app, ["run", "-q", "env=toy", "rounds=1", "steps_per_round=64", f"run_dir={run_dir}"]
    )
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["resume", "-q", str(run_dir), "rounds=2"])
    assert res.exit_code == 0, res.output
    assert "6 versions" in res.stdout
    res = runner.invoke(app, ["resume", str(tmp_path / "nothing")])
    assert res.exit_code == 1 and "nothing does not exist" in res.output


@pytest.mark.slow
def test_sigkill_mid_run_then_resume_loses_no_committed_phase(tmp_path):
    """A run killed with SIGKILL (no chance to clean up) resumes after its last phase."""
    import signal
    import time

    run_dir = tmp_path / "killed"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "spwrap.cli.root",
            "run",
            "-q",
            "env=toy",
            "rounds=10",
            "steps_per_round=512",
            "algo.n_epochs=2",
            f"run_dir={run_dir}",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.time() + 120
    committed = 0
    while time.time() < deadline and committed < 4:
        time.sleep(0.2)
        if (run_dir / "run.db").exists():
            try:
                conn = sqlite3.connect(run_dir / "run.db", timeout=1)
                (committed,) = conn.execute("SELECT count(*) FROM phases").fetchone()
                conn.close()
            except sqlite3.OperationalError:
                pass
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert 4 <= committed < 21, f"killed after {committed} of 21 phases: not mid-run"
    res = spwrap("resume", "-q", str(run_dir), timeout=600)
    assert res.returncode == 0, res.stderr
    conn = sqlite3.connect(run_dir / "run.db")
    seqs = [s for (s,) in conn.execute("SELECT seq FROM phases ORDER BY seq")]
    (n_versions,) = conn.execute("SELECT count(*) FROM versions").fetchone()
    conn.close()
    assert seqs == list(range(1 + 10 * 2)) and n_versions == 2 + 10 * 2
    # every archived file is intact (hash verified on load)
    from spwrap.storage.archive import Archive
    from spwrap.storage.store import RunStore

    store = RunStore(run_dir / "run.db")
    archive = Archive(run_dir, store)
    for v in store.versions():
        archive.load(v.id)
    store.close()


def test_a_round_without_a_finished_episode_shows_a_dash_not_nan(tmp_path):
    run = tmp_path / "long"
    res = runner.invoke(
        app,
        [
            "run",
            "-q",
            "env=arena",  # 1000-step episodes: none ends in 64 steps
            "rounds=1",
            "steps_per_round=64",
            "algo.n_epochs=1",
            f"run_dir={run}",
        ],
    )
    assert res.exit_code == 0, res.output
    lines = [ln for ln in res.stdout.splitlines() if ln.strip().startswith(("predator", "prey"))]
    assert len(lines) == 2 and "nan" not in res.stdout
    assert all("last round win rate -, mean episode length -" in ln for ln in lines), lines
    # no number where nothing was measured: an empty cell, JSON null in run.db (never NaN,
    # which is not JSON: SQLite's json functions and other readers refuse it)
    with open(run / "metrics.csv") as f:
        table = list(csv.DictReader(f))
    assert [r["win_rate"] for r in table] == ["", ""] and [r["episodes"] for r in table] == [
        "0",
        "0",
    ]
    conn = sqlite3.connect(run / "run.db")
    rates = conn.execute(
        "SELECT json_extract(metrics, '$.win_rate') FROM versions WHERE round >= 0"
    ).fetchall()
    conn.close()
    assert rates and all(r == (None,) for r in rates)
