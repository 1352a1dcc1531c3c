"""Writes and reads outside the run, hangs and faults mid-way, as a hostile or careless user
meets them (issue 24, points 3, 4, 5): each case is one ``error:`` line, exit code 1, within
seconds, with the run's files unchanged and nothing outside the run touched (a sentinel
folder ``outside/``, which the links point into, keeps its listing, sizes and mtimes).

The rules (one home: :mod:`spwrap.trust`): spwrap writes only inside the run (or the sweep,
or the ``out=`` the user named), never through a link; it opens only folders and regular
files of a run (a FIFO never blocks it); it starts a run only in a new or an empty folder;
``out=`` never lies in a run's data folders.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import time
from pathlib import Path

import pytest
from faultkit import error_line, spwrap_inproc, tree_hashes

from spwrap import api
from spwrap.errors import SpwrapError

BASE = ["env=toy", "rounds=2", "steps_per_round=64", "algo.n_epochs=1", "seed=0"]
SWEEP = ["env=toy", "seed=0,1", "rounds=1", "steps_per_round=64", "algo.n_epochs=1"]
VERSION = "archive/prey/prey-p0-v0001.safetensors"


def snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    """Every entry under ``folder`` (links not followed): (size, mtime in ns)."""
    out = {}
    for d, dirs, files in os.walk(folder, followlinks=False):
        for n in (*dirs, *files):
            st = os.lstat(Path(d) / n)
            out[str((Path(d) / n).relative_to(folder))] = (st.st_size, st.st_mtime_ns)
    return out


# --- setups: (run, outside) -> None -----------------------------------------------------------
def nothing(run: Path, outside: Path) -> None:
    pass


def link_folder(rel: str, copy: bool = True):
    """``RUN/rel`` moved to ``outside/`` (or an empty folder there) and linked back."""

    def setup(run: Path, outside: Path) -> None:
        target = outside / rel.replace("/", "_")
        src = run / rel
        if copy and src.exists():
            shutil.move(str(src), target)
        else:
            if src.exists():
                shutil.rmtree(src)
            target.mkdir()
        src.symlink_to(target, target_is_directory=True)

    setup.__name__ = f"link_{rel}"
    return setup


def link_file(rel: str):
    """``RUN/rel`` moved to ``outside/`` and linked back (a dangling link if it was absent)."""

    def setup(run: Path, outside: Path) -> None:
        target = outside / rel.replace("/", "_")
        if (run / rel).exists():
            shutil.move(str(run / rel), target)
        (run / rel).symlink_to(target)

    return setup


def fifo(rel: str):
    """``RUN/rel`` replaced by a FIFO that no one writes: opening it would block for ever."""

    def setup(run: Path, outside: Path) -> None:
        p = run / rel
        if p.exists():
            p.unlink()
        os.mkfifo(p)

    return setup


def first_learner(kind: str):
    def setup(run: Path, outside: Path) -> None:
        rel = str(sorted((run / "learners").glob("*.safetensors"))[0].relative_to(run))
        (link_file if kind == "link" else fifo)(rel)(run, outside)

    return setup


def a_file_in(rel: str):
    def setup(run: Path, outside: Path) -> None:
        (run / rel).mkdir(parents=True, exist_ok=True)
        (run / rel / "notes.txt").write_text("mine")

    return setup


def config_only(run: Path, outside: Path) -> None:
    """A user's folder holding only a config.yaml (no run.lock: not a killed new run)."""
    (outside / "cfg").mkdir()
    (outside / "cfg" / "config.yaml").write_text("env: toy\n")


R = "{run}"
OUT = "{outside}"
CASES = [
    # writes through a link to elsewhere: refused before anything is read or written
    ("tournament-evaluation-link", link_folder("evaluation", False), ["tournament", R], "link"),
    ("gauntlet-evaluation-link", link_folder("evaluation", False), ["gauntlet", R], "link"),
    ("report-evaluation-link", link_folder("evaluation", False), ["report", R], "link"),
    ("tournament-figures-link", link_folder("figures", False), ["tournament", R], "figures"),
    ("report-figures-link", link_folder("figures", False), ["report", R], "figures"),
    ("gauntlet-figures-link", link_folder("figures", False), ["gauntlet", R], "figures"),
    ("resume-tb-link", link_folder("tb"), ["resume", R, "rounds=3"], "tb is a symbolic link"),
    ("resume-tb-team-link", link_folder("tb/predator"), ["resume", R, "rounds=3"], "predator"),
    ("resume-learners-link", link_folder("learners"), ["resume", R, "rounds=3"], "learners"),
    ("resume-archive-link", link_folder("archive"), ["resume", R, "rounds=3"], "archive"),
    ("tournament-archive-link", link_folder("archive"), ["tournament", R], "archive"),
    ("play-archive-team-link", link_folder("archive/prey"), ["play", R], "prey"),
    ("export-export-link", link_folder("export", False), ["export", R, "team=prey"], "export"),
    ("tournament-db-link", link_file("run.db"), ["tournament", R], "run.db is a symbolic"),
    ("resume-db-link", link_file("run.db"), ["resume", R, "rounds=3"], "run.db is a symbolic"),
    ("report-db-link", link_file("run.db"), ["report", R], "run.db is a symbolic"),
    ("tournament-wal-link", link_file("run.db-wal"), ["tournament", R], "run.db-wal"),
    ("resume-config-link", link_file("config.yaml"), ["resume", R, "rounds=3"], "config.yaml"),
    ("play-config-link", link_file("config.yaml"), ["play", R], "config.yaml"),
    ("resume-metrics-link", link_file("metrics.csv"), ["resume", R, "rounds=3"], "metrics.csv"),
    ("resume-lock-link", link_file("run.lock"), ["resume", R, "rounds=3"], "run.lock"),
    ("resume-learner-file-link", first_learner("link"), ["resume", R, "rounds=3"], "link"),
    (
        "tournament-result-file-link",
        link_file("evaluation/tournament.json"),
        ["tournament", R],
        "tournament.json is a symbolic link",
    ),
    ("export-version-link", link_file(VERSION), ["export", R, "team=prey", "version=1"], "link"),
    # non-regular files: refused before they are opened (a FIFO would block for ever)
    ("export-version-fifo", fifo(VERSION), ["export", R, "team=prey", "version=1"], "FIFO"),
    ("tournament-version-fifo", fifo(VERSION), ["tournament", R], "FIFO"),
    ("resume-learner-fifo", first_learner("fifo"), ["resume", R, "rounds=3"], "FIFO"),
    ("tournament-config-fifo", fifo("config.yaml"), ["tournament", R], "config.yaml is a FIFO"),
    ("resume-config-fifo", fifo("config.yaml"), ["resume", R, "rounds=3"], "FIFO"),
    ("report-metrics-fifo", fifo("metrics.csv"), ["report", R], "metrics.csv is a FIFO"),
    ("play-db-fifo", fifo("run.db"), ["play", R], "run.db is a FIFO"),
    # a run starts only in a new or an empty folder
    ("run-in-root", nothing, ["run", *BASE, "run_dir=/"], "run_dir=/ is not empty"),
    ("run-in-etc", nothing, ["run", *BASE, "run_dir=/etc"], "holds no spwrap run"),
    ("run-in-outside", nothing, ["run", *BASE, f"run_dir={OUT}"], "sentinel.txt"),
    ("run-in-archive", nothing, ["run", *BASE, "run_dir={run}/archive"], "not empty"),
    ("run-in-user-folder", a_file_in("mine"), ["run", *BASE, "run_dir={run}/mine"], "notes.txt"),
    (
        "run-in-folder-with-a-config",
        config_only,
        ["run", *BASE, f"run_dir={OUT}/cfg"],
        "config.yaml",
    ),
    # out= never inside a run's data folders
    ("report-out-archive", nothing, ["report", R, "out={run}/archive"], "archive/ folder"),
    ("report-out-archive-team", nothing, ["report", R, "out={run}/archive/prey"], "archive/"),
    ("report-out-learners", nothing, ["report", R, "out={run}/learners/x"], "learners/ folder"),
    ("report-out-tb", nothing, ["report", R, "out={run}/tb"], "tb/ folder"),
    ("report-out-evaluation", nothing, ["report", R, "out={run}/evaluation"], "evaluation/"),
    (
        "export-out-archive",
        nothing,
        ["export", R, "team=prey", "out={run}/archive/prey/p.onnx"],
        "archive/ folder",
    ),
    (
        "export-out-learners",
        nothing,
        ["export", R, "team=prey", "out={run}/learners/p.onnx"],
        "learners/",
    ),
]


@pytest.fixture(scope="module")
def base_run(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("links") / "run"
    api.run([*BASE, f"run_dir={d}"])
    api.tournament(d)  # evaluation/tournament.json exists
    return d


def test_the_table_has_its_cases_and_unique_ids():
    ids = [c[0] for c in CASES]
    assert len(ids) == len(set(ids)) and len(ids) >= 40


def _prepared(base_run: Path, tmp_path: Path, setup) -> tuple[Path, Path]:
    run = tmp_path / "run"
    shutil.copytree(base_run, run, symlinks=True)
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "sentinel.txt").write_text("untouched")
    setup(run, outside)
    return run, outside


@pytest.mark.parametrize("name, setup, args, fragment", CASES, ids=[c[0] for c in CASES])
def test_outside_the_run_nothing_is_touched(base_run, tmp_path, name, setup, args, fragment):
    run, outside = _prepared(base_run, tmp_path, setup)
    before, seen = tree_hashes(run), snapshot(outside)
    t0 = time.monotonic()
    res = spwrap_inproc(*[a.format(run=run, outside=outside) for a in args])
    line = error_line(res)
    assert fragment in line, line
    assert time.monotonic() - t0 < 60  # refused, not hung (a FIFO read would never return)
    assert tree_hashes(run) == before
    assert snapshot(outside) == seen


# --- the same rules through the Python API ------------------------------------------------
API = [
    ("tournament", link_folder("evaluation", False), lambda r, o: api.tournament(r), "link"),
    ("gauntlet", link_folder("figures", False), lambda r, o: api.gauntlet(r), "figures"),
    ("resume", link_folder("tb"), lambda r, o: api.resume(r, ["rounds=3"]), "tb"),
    ("export-fifo", fifo(VERSION), lambda r, o: api.export(r, ["team=prey", "version=1"]), "FIFO"),
    ("run-root", nothing, lambda r, o: api.run([*BASE, "run_dir=/"]), "not empty"),
    ("run-outside", nothing, lambda r, o: api.run([*BASE, f"run_dir={o}"]), "not empty"),
    ("report-out", nothing, lambda r, o: api.report([r], [f"out={r}/archive"]), "archive/"),
    ("db-link", link_file("run.db"), lambda r, o: api.tournament(r), "symbolic link"),
]


@pytest.mark.parametrize("name, setup, call, fragment", API, ids=[c[0] for c in API])
def test_the_library_keeps_the_same_rules(base_run, tmp_path, name, setup, call, fragment):
    run, outside = _prepared(base_run, tmp_path, setup)
    before, seen = tree_hashes(run), snapshot(outside)
    with pytest.raises(SpwrapError) as exc:
        call(run, outside)
    assert fragment in str(exc.value) and "\n" not in str(exc.value)
    assert tree_hashes(run) == before
    assert snapshot(outside) == seen


def test_the_wrapper_starts_only_in_an_empty_folder_and_opens_no_link(base_run, tmp_path):
    from spwrap import SelfPlayWrapper
    from spwrap.builtin.toy import ToyTag

    busy = tmp_path / "busy"
    busy.mkdir()
    (busy / "thesis.tex").write_text("mine")
    with pytest.raises(SpwrapError, match="not empty"):
        SelfPlayWrapper(ToyTag, {"predator": "predator_*", "prey": "prey_*"}, run_dir=busy)
    assert os.listdir(busy) == ["thesis.tex"]
    (tmp_path / "w").mkdir()
    run, outside = _prepared(base_run, tmp_path / "w", link_file("run.db"))
    seen = snapshot(outside)
    with pytest.raises(SpwrapError, match="run.db is a symbolic link"):
        SelfPlayWrapper.open(run)
    assert snapshot(outside) == seen


def test_an_empty_folder_and_a_hidden_file_are_fine_for_a_new_run(tmp_path):
    """The documented successes of the new-folder rule: an empty folder, or one holding
    only hidden files (``.git``-style), becomes the run."""
    d = tmp_path / "empty"
    d.mkdir()
    (d / ".keep").write_text("")
    api.run([*BASE, "rounds=1", f"run_dir={d}"])
    assert (d / "run.db").is_file() and (d / ".keep").is_file()
    killed = tmp_path / "killed"  # a new run killed before its run.db appeared
    killed.mkdir()
    (killed / "run.lock").write_text("{}")
    (killed / "config.yaml").write_text("env: toy\n")
    api.run([*BASE, "rounds=1", f"run_dir={killed}"])
    assert (killed / "run.db").is_file()


# --- sweeps ----------------------------------------------------------------------------------
def sweep_case(tmp_path: Path, setup) -> tuple[Path, Path, list[str]]:
    sw = tmp_path / "sweep"
    sw.mkdir()
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "sentinel.txt").write_text("untouched")
    setup(sw, outside)
    return sw, outside, ["sweep", *SWEEP, f"sweep_dir={sw}"]


def run_folder_link(sw: Path, outside: Path) -> None:
    (outside / "elsewhere").mkdir()
    (sw / "seed-1").symlink_to(outside / "elsewhere", target_is_directory=True)


def lock_loop(sw: Path, outside: Path) -> None:
    (sw / "sweep.lock").symlink_to(sw / "sweep.lock")


def lock_dangling(sw: Path, outside: Path) -> None:
    (sw / "sweep.lock").symlink_to(outside / "made-through-the-link")


def status_link(sw: Path, outside: Path) -> None:
    (sw / "status.json").symlink_to(outside / "sentinel.txt")


def status_fifo(sw: Path, outside: Path) -> None:
    os.mkfifo(sw / "status.json")


def status_folder(sw: Path, outside: Path) -> None:
    (sw / "status.json").mkdir()


def sweep_yaml_link(sw: Path, outside: Path) -> None:
    (sw / "sweep.yaml").symlink_to(outside / "sentinel.txt")


SWEEP_CASES = [
    ("run-folder-link", run_folder_link, "seed-1 is a symbolic link"),
    ("lock-symlink-loop", lock_loop, "sweep.lock is a symbolic link"),
    ("lock-dangling-link", lock_dangling, "sweep.lock is a symbolic link"),
    ("status-link", status_link, "status.json is a symbolic link"),
    ("status-fifo", status_fifo, "status.json is a FIFO"),
    ("status-folder", status_folder, "status.json is a folder, not a file"),
    ("sweep-yaml-link", sweep_yaml_link, "sweep.yaml"),
]


@pytest.mark.parametrize("name, setup, fragment", SWEEP_CASES, ids=[c[0] for c in SWEEP_CASES])
def test_a_sweep_writes_only_inside_itself(tmp_path, name, setup, fragment):
    sw, outside, args = sweep_case(tmp_path, setup)
    seen, inside = snapshot(outside), snapshot(sw)
    line = error_line(spwrap_inproc(*args))
    assert fragment in line, line
    assert snapshot(outside) == seen
    assert snapshot(sw) == inside  # no run trained, no temp file left
    assert not any(p.name.startswith(".") for p in sw.iterdir())


@pytest.mark.parametrize("name", ["status.json", "sweep.yaml"])
def test_a_full_disk_at_the_sweeps_own_files_is_one_line(tmp_path, monkeypatch, name):
    import spwrap.sweep.dir as sweep_dir

    write = sweep_dir.atomic_write

    def full(path, data):
        if path.name == name:
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        write(path, data)

    monkeypatch.setattr(sweep_dir, "atomic_write", full)
    sw = tmp_path / "sweep"
    line = error_line(spwrap_inproc("sweep", *SWEEP, f"sweep_dir={sw}"))
    assert f"{name}: No space left on device" in line, line
    assert not (sw / "seed-0").exists()  # refused before any run trained


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["ray.num_cpus=2", "ray.num_cpus_per_run=3"], "ray.num_cpus_per_run=3 is more than"),
        (["ray.num_cpus=1", "threads=2"], "threads=2 is more than ray.num_cpus=1"),
        (["ray.address=127.0.0.1:1"], "cannot reach a Ray cluster there"),
        (["ray.address=ray://127.0.0.1:1"], "cannot reach a Ray cluster there"),
        (["ray.address=127.0.0.1:http"], "is not a number"),
        (["ray.address=127.0.0.1:99999"], "is not a number"),
    ],
    ids=[
        "cpus-above-num-cpus",
        "threads-above-num-cpus",
        "unreachable",
        "unreachable-client",
        "port-text",
        "port-too-big",
    ],
)
def test_ray_requests_that_would_hang_are_refused_at_once(tmp_path, args, fragment):
    pytest.importorskip("ray")
    import ray

    sw = tmp_path / "sweep"
    t0 = time.monotonic()
    line = error_line(spwrap_inproc("sweep", *SWEEP, "executor=ray", *args, f"sweep_dir={sw}"))
    assert fragment in line, line
    assert time.monotonic() - t0 < 30 and not sw.exists() and not ray.is_initialized()


@pytest.mark.slow
def test_a_task_larger_than_the_ray_cluster_is_refused(tmp_path):
    """A local Ray of 2 CPUs, a run that asks 64: refused once Ray says what it has."""
    pytest.importorskip("ray")
    import ray

    sw = tmp_path / "sweep"
    args = ["executor=ray", "ray.num_cpus_per_run=64", f"sweep_dir={sw}"]
    line = error_line(spwrap_inproc("sweep", *SWEEP, *args))
    assert "more than the" in line and "CPUs of the Ray cluster" in line, line
    assert not ray.is_initialized()
    assert not any(sw.glob("seed-*/run.db"))


# --- faults mid-way --------------------------------------------------------------------------
def test_a_full_disk_under_tensorboard_is_one_line_without_a_thread_traceback(
    base_run, tmp_path, monkeypatch
):
    """TensorBoard writes its events in a thread; a full disk there used to print an
    "Exception in thread" traceback beside the error line."""
    from tensorboard.summary.writer import record_writer

    def full(self, data):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(record_writer.RecordWriter, "write", full)
    run = tmp_path / "run"
    shutil.copytree(base_run, run)
    res = spwrap_inproc("resume", run, "rounds=3")
    line = error_line(res)  # one line: no "Exception in thread" beside it
    assert "disk full" in line and "spwrap resume" in line, line
    assert "Exception in thread" not in res.stderr


@pytest.mark.slow
def test_sigterm_stops_a_sweep_as_ctrl_c_does(tmp_path):
    import signal
    import subprocess
    import sys

    sw = tmp_path / "sweep"
    args = ["env=toy", "seed=0,1", "rounds=500", "steps_per_round=64", "algo.n_epochs=1"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "spwrap.cli", "sweep", *args, f"sweep_dir={sw}", "-q"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:
            try:
                status = json.loads((sw / "status.json").read_text())
            except (OSError, ValueError):
                status = {"runs": {}}
            if any(r["status"] == "running" for r in status["runs"].values()):
                break
            time.sleep(0.5)
        else:
            pytest.fail("the sweep never started a run")
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err[-2000:]
    assert "Traceback" not in err and "interrupted: every run keeps its committed phases" in err
    runs = json.loads((sw / "status.json").read_text())["runs"]
    assert not any(r["status"] == "running" for r in runs.values()), runs


@pytest.mark.slow
def test_the_report_of_a_sweep_over_different_envs_says_why_it_has_no_crosstest(tmp_path):
    sw = tmp_path / "sweep"
    grid = ["env=toy", "env.size=5,6", "rounds=1", "steps_per_round=64", "algo.n_epochs=1"]
    res = api.sweep([*grid, f"sweep_dir={sw}"])
    assert res.ok and res.crosstest is None and "different envs" in (res.crosstest_note or "")
    out = spwrap_inproc("report", sw, "episodes=1")
    assert out.code == 0 and "Traceback" not in out.stderr, out.stderr[-2000:]
    md = (sw / "report.md").read_text()
    assert "Not computed: the runs were trained on different envs" in md
    assert "toy with env.size=5 in env.size-5; toy with env.size=6 in env.size-6" in md
    assert not (sw / "crosstest.json").exists()
    again = api.report([sw], ["episodes=1", f"out={tmp_path / 'rep'}"])
    assert again.grouped is None and again.crosstest is None
