"""A run directory is data: the write lock, resume from any moment, the config guard, paths
that stay inside the run, env factories by contract, a full disk."""

from __future__ import annotations

import csv
import errno
import os
import shutil
import sqlite3
import subprocess
import sys
import time

import pytest
from faultkit import error_line, spwrap, tree_hashes
from runkit import Crash, CrashAfter, rows

from spwrap import api
from spwrap.errors import RunLockedError, RunStateError
from spwrap.storage.lock import RunLock

TINY = ["env=toy", "rounds=2", "steps_per_round=64", "algo.n_epochs=1", "seed=0"]


def _hashes(run_dir):
    return dict(rows(run_dir, "SELECT id, sha256 FROM versions"))


@pytest.fixture(scope="module")
def done_run(tmp_path_factory):
    """One finished tiny run, copied by the tests that change it."""
    d = tmp_path_factory.mktemp("done") / "run"
    api.run([*TINY, f"run_dir={d}"])
    return d


def _copy(done_run, tmp_path, name="run"):
    dst = tmp_path / name
    shutil.copytree(done_run, dst)
    return dst


# --- the lock --------------------------------------------------------------------------
def test_a_second_writer_is_refused_with_the_holders_pid(done_run, tmp_path):
    run_dir = _copy(done_run, tmp_path)
    before = tree_hashes(run_dir)
    with RunLock(run_dir):
        with pytest.raises(RunLockedError, match=rf"in use by pid {os.getpid()} since 20"):
            api.resume(run_dir, ["rounds=3"])
    assert tree_hashes(run_dir) == before
    api.resume(run_dir, ["rounds=3"])  # released: the next writer gets it
    assert len(_hashes(run_dir)) == 8


def test_the_lock_of_a_killed_process_is_free(tmp_path):
    run_dir = tmp_path / "r"
    run_dir.mkdir()
    code = (
        "import os, sys; from spwrap.storage.lock import RunLock; RunLock(sys.argv[1]).acquire(); "
        "os.kill(os.getpid(), 9)"
    )
    subprocess.run([sys.executable, "-c", code, str(run_dir)], check=False)
    assert (run_dir / "run.lock").exists()
    with RunLock(run_dir) as lock:
        assert lock.held


@pytest.mark.slow
def test_two_concurrent_resumes_the_second_is_refused_the_first_finishes(done_run, tmp_path):
    run_dir = _copy(done_run, tmp_path)
    first = subprocess.Popen(
        [sys.executable, "-m", "spwrap.cli", "resume", "-q", str(run_dir), "rounds=30"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + 60
    while time.time() < deadline:  # wait until the first holds the lock
        try:
            with RunLock(run_dir):
                pass
        except RunLockedError:
            break
        time.sleep(0.05)
    second = spwrap("resume", "-q", str(run_dir), "rounds=30")
    line = error_line(second)
    assert f"in use by pid {first.pid}" in line
    out, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    assert rows(run_dir, "SELECT max(seq) FROM phases") == [(60,)]


# --- resume from any moment ------------------------------------------------------------
def test_resume_of_a_run_killed_before_its_first_phase_starts_it_over(tmp_path, monkeypatch):
    ref = tmp_path / "ref"
    api.run([*TINY, f"run_dir={ref}"])
    from spwrap.storage.store import RunStore
    from spwrap.training.trainer import Trainer

    killed = tmp_path / "killed"

    class Killed(BaseException):
        pass

    def die(*a, **k):
        raise Killed()

    # A kill after the initial versions and checkpoints are written, before the commit:
    # no cleanup runs (SIGKILL), so the versions and learner files are left behind.
    with monkeypatch.context() as m:
        m.setattr(RunStore, "complete_phase", die)
        m.setattr(Trainer, "_abandon", lambda self: self.close())
        with pytest.raises(Killed):
            api.run([*TINY, f"run_dir={killed}"])
    assert rows(killed, "SELECT count(*) FROM phases") == [(0,)]
    assert rows(killed, "SELECT count(*) FROM versions") == [(2,)]
    res = spwrap("run", *TINY, f"run_dir={killed}")
    assert "spwrap resume" in error_line(res)
    api.resume(killed)
    assert _hashes(killed) == _hashes(ref)
    assert rows(killed, "SELECT seq FROM phases ORDER BY seq") == [(0,), (1,), (2,), (3,), (4,)]


def test_metrics_csv_is_rebuilt_from_the_committed_phases(tmp_path):
    ref = tmp_path / "ref"
    api.run([*TINY, f"run_dir={ref}"])
    run_dir = tmp_path / "r"
    with pytest.raises(Crash):
        api.run([*TINY, f"run_dir={run_dir}"], reporter=CrashAfter(2))
    # a kill between a commit and its metrics row: the row is lost
    lines = (run_dir / "metrics.csv").read_text().splitlines()
    (run_dir / "metrics.csv").write_text("\n".join(lines[:-1]) + "\n")
    api.resume(run_dir)

    def table(d):
        with open(d / "metrics.csv") as f:
            return [
                (r["round"], r["team"], r["version"], r["episodes"], r["win_rate"])
                for r in csv.DictReader(f)
            ]

    assert table(run_dir) == table(ref)


# --- the config guard ------------------------------------------------------------------
@pytest.mark.parametrize(
    "edit, fragment",
    [
        (("steps_per_round: 64", "steps_per_round: 128"), "steps_per_round: 64 -> 128"),
        # a CLI process each: the other keys in the slow suite (CI runs both)
        pytest.param(("name: uniform", "name: latest"), "sampler.name", marks=pytest.mark.slow),
        pytest.param(("seed: 0", "seed: 5"), "seed: 0 -> 5", marks=pytest.mark.slow),
    ],
)
def test_resume_refuses_an_edited_config_and_names_the_key(done_run, tmp_path, edit, fragment):
    run_dir = _copy(done_run, tmp_path)
    cfg = run_dir / "config.yaml"
    cfg.write_text(cfg.read_text().replace(*edit, 1))
    before = tree_hashes(run_dir)
    line = error_line(spwrap("resume", str(run_dir), "rounds=3"))
    assert fragment in line and "only rounds= may change" in line
    assert tree_hashes(run_dir) == before


def test_resume_may_change_rounds_in_the_file_or_as_an_argument(done_run, tmp_path):
    run_dir = _copy(done_run, tmp_path)
    cfg = run_dir / "config.yaml"
    cfg.write_text(cfg.read_text().replace("rounds: 2", "rounds: 3"))
    api.resume(run_dir)
    assert len(_hashes(run_dir)) == 8


# --- paths stay inside the run ---------------------------------------------------------
@pytest.mark.parametrize(
    "path",
    [
        "../../outside.safetensors",
        # a CLI process each: the other forms in the slow suite (CI runs both)
        pytest.param("/ABS/outside.safetensors", marks=pytest.mark.slow),
        pytest.param("archive/../../outside.safetensors", marks=pytest.mark.slow),
        pytest.param("config.yaml", marks=pytest.mark.slow),
    ],
)
def test_a_version_row_pointing_outside_the_archive_is_refused(done_run, tmp_path, path):
    run_dir = _copy(done_run, tmp_path)
    outside = tmp_path / "outside.safetensors"
    outside.write_bytes(b"precious")
    path = path.replace("/ABS", str(tmp_path))
    conn = sqlite3.connect(run_dir / "run.db")
    # an unreferenced row (resume discards it) and a referenced one (evaluation loads it)
    conn.execute(
        "INSERT INTO versions SELECT 'prey-p0-v0099', team, population, 99, round, "
        "timesteps, sha256, ?, created_at, metrics FROM versions "
        "WHERE id = 'prey-p0-v0002'",
        (path,),
    )
    conn.commit()
    conn.close()
    line = error_line(spwrap("resume", str(run_dir), "rounds=3"))
    assert "version prey-p0-v0099" in line and "outside the run" in line
    assert outside.read_bytes() == b"precious" and (run_dir / "config.yaml").exists()


# --- env factories by contract ---------------------------------------------------------
def _craft_env(run_dir, module, kwargs):
    cfg = run_dir / "config.yaml"
    import yaml

    data = yaml.safe_load(cfg.read_text())
    data["env"] = {"name": "pettingzoo", "module": module, "kwargs": kwargs}
    data["teams"] = {
        "predator": {"agents": ["predator_*"], "algo": None},
        "prey": {"agents": ["prey_*"], "algo": None},
    }
    cfg.write_text(yaml.safe_dump(data))


@pytest.mark.parametrize(
    "command",
    [
        ("resume", "{run}"),
        # a CLI process each: the readers in the slow suite (CI runs both)
        pytest.param(("tournament", "{run}"), marks=pytest.mark.slow),
        pytest.param(("play", "{run}"), marks=pytest.mark.slow),
        pytest.param(("report", "{run}", "out={tmp}/rep"), marks=pytest.mark.slow),
    ],
)
def test_os_system_as_env_factory_runs_nothing(done_run, tmp_path, command):
    run_dir = _copy(done_run, tmp_path)
    marker = tmp_path / "pwned"
    _craft_env(run_dir, "os:system", {"command": f"touch {marker}"})
    before = tree_hashes(run_dir)
    args = [a.format(run=run_dir, tmp=tmp_path) for a in command]
    line = error_line(spwrap(*args))
    assert "not an env factory" in line
    assert not marker.exists()
    assert tree_hashes(run_dir) == before


@pytest.mark.parametrize(
    "command",
    [
        "resume",
        # a CLI process each: the readers in the slow suite (CI runs both)
        pytest.param("tournament", marks=pytest.mark.slow),
        pytest.param("play", marks=pytest.mark.slow),
    ],
)
def test_a_module_inside_the_run_is_never_imported(done_run, tmp_path, command):
    run_dir = _copy(done_run, tmp_path)
    marker = tmp_path / "pwned"
    (run_dir / "evil_env.py").write_text(
        f"open({str(marker)!r}, 'w').close()\ndef parallel_env(**kw):\n    raise SystemExit\n"
    )
    _craft_env(run_dir, "evil_env", {})
    line = error_line(spwrap(command, ".", cwd=run_dir))
    assert "cannot be imported" in line
    assert not marker.exists()


# --- a full disk -----------------------------------------------------------------------
def test_a_full_disk_is_one_line_and_the_run_resumes(tmp_path, monkeypatch):
    ref = tmp_path / "ref"
    api.run([*TINY, f"run_dir={ref}"])
    import spwrap.storage.archive as archive_mod

    run_dir = tmp_path / "r"
    real = archive_mod.atomic_write
    calls = {"n": 0}

    def full(path, data):
        calls["n"] += 1
        if calls["n"] == 5:  # a version of a later phase
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        real(path, data)

    with monkeypatch.context() as m:
        m.setattr(archive_mod, "atomic_write", full)
        with pytest.raises(RunStateError, match=r"disk full while writing .*spwrap resume"):
            api.run([*TINY, f"run_dir={run_dir}"])
    api.resume(run_dir)
    assert _hashes(run_dir) == _hashes(ref)


def test_a_full_disk_during_setup_removes_the_new_run(tmp_path, monkeypatch):
    import spwrap.storage.archive as archive_mod

    def full(path, data):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(archive_mod, "atomic_write", full)
    with pytest.raises(RunStateError, match="the new run was removed"):
        api.run([*TINY, f"run_dir={tmp_path}/r"])
    assert not (tmp_path / "r").exists()


def test_phases_are_generated_lazily():
    from spwrap.config.schema import load_config
    from spwrap.training.trainer import Trainer

    cfg = load_config(["env=toy", f"rounds={10**9}"])
    t = Trainer.__new__(Trainer)
    t.raw, t.team_order, t.population_size = cfg.raw, ["predator", "prey"], 1
    gen = t.phases(2 * (10**9 - 1))
    assert next(gen) == (10**9 - 1, "predator", 0) and next(gen) == (10**9 - 1, "prey", 0)
    assert next(gen, None) is None and t.n_phases() == 2 * 10**9
