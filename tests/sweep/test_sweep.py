"""``spwrap sweep``: the grid syntax, run names, validation before anything is written, and
real sweeps on the toy env: local and Ray executors give the bits of plain runs, a rerun
trains nothing, a driver killed with SIGKILL loses no committed phase, a failing run and a
run in use leave the others done (exit 1)."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from faultkit import error_line, spwrap, spwrap_inproc, tree_hashes

from spwrap import api
from spwrap.config.schema import load_config
from spwrap.errors import ConfigError
from spwrap.executors.local import ProcessExecutor
from spwrap.executors.tasks import TaskFailed
from spwrap.storage.lock import RunLock
from spwrap.sweep.plan import check_same_sweep, parse_args, plan_sweep, read_sweep_file
from spwrap.sweep.spec import Sweep, expand, load_sweep, run_name, run_names, split_values

BASE = ["env=toy", "rounds=2", "steps_per_round=64", "algo.n_epochs=1", "crosstest=false"]
GRID = ["sampler=uniform,latest", "seed=0,1"]
NAMES = [
    "sampler-uniform_seed-0",
    "sampler-uniform_seed-1",
    "sampler-latest_seed-0",
    "sampler-latest_seed-1",
]
CELLS = [
    ["sampler=uniform", "seed=0"],
    ["sampler=uniform", "seed=1"],
    ["sampler=latest", "seed=0"],
    ["sampler=latest", "seed=1"],
]


def versions(run_dir: Path) -> list[tuple]:
    conn = sqlite3.connect(f"file:{run_dir / 'run.db'}?mode=ro", uri=True, timeout=10)
    try:
        return conn.execute("SELECT id, sha256 FROM versions ORDER BY id").fetchall()
    finally:
        conn.close()


def phases(run_dir: Path) -> list[tuple]:
    conn = sqlite3.connect(f"file:{run_dir / 'run.db'}?mode=ro", uri=True, timeout=10)
    try:
        return conn.execute(
            "SELECT seq, round, team, population, completed_at FROM phases ORDER BY seq"
        ).fetchall()
    finally:
        conn.close()


def archives(sweep_dir: Path) -> dict[str, list[tuple]]:
    return {n: versions(sweep_dir / n) for n in NAMES}


# --- the grid syntax and names ------------------------------------------------------------
@pytest.mark.parametrize(
    "text, parts",
    [
        ("a,b,c", ["a", "b", "c"]),
        ("[64,64]", ["[64,64]"]),
        ("[64,64],[32,32]", ["[64,64]", "[32,32]"]),
        ("{a: 1, b: 2},{a: 3}", ["{a: 1, b: 2}", "{a: 3}"]),
        ("'x,y',z", ["'x,y'", "z"]),
        ('"x,y"', ['"x,y"']),
        ("it's,fine", ["it's", "fine"]),
        ("single", ["single"]),
        ("", [""]),
    ],
)
def test_commas_outside_brackets_and_quotes_split_values(text, parts):
    assert split_values(text) == parts


@pytest.mark.parametrize("text", ["[1,2", "'a,b", "{a: [1, 2}"])
def test_an_unclosed_bracket_or_quote_is_one_line(text):
    with pytest.raises(ConfigError, match="unclosed"):
        split_values(text)


def test_arguments_sort_into_overrides_axes_and_settings():
    c = parse_args(
        [
            "env=toy",
            "sampler=uniform,latest,pfsp",
            "seed=0,1,2",
            "algo.net_arch=[64,64]",
            "teams.prey='prey_0,prey_1'",
            "rounds=20",
            "max_parallel=2",
            "ray.address=auto",
            "executor=ray",
            "sweep_dir=out/s",
            "env.size=3,4",
            "env.size=5",
        ]
    )
    assert c.axes == {"sampler": ["uniform", "latest", "pfsp"], "seed": [0, 1, 2]}
    assert c.tree["algo"] == {"net_arch": [64, 64]}
    assert c.tree["teams"]["prey"] == {"agents": ["prey_0", "prey_1"]}  # quoted: one value
    assert c.tree["rounds"] == 20 and c.tree["env"] == {"name": "toy", "size": 5}  # later wins
    assert c.settings == {
        "max_parallel": 2,
        "ray": {"address": "auto"},
        "executor": "ray",
        "sweep_dir": "out/s",
    }
    assert parse_args(["seed=0,'1'"]).axes == {"seed": [0, "1"]}  # quoted: a string


@pytest.mark.parametrize(
    "args, message",
    [
        (["seed=0,1,0"], "lists 0 twice"),
        (["seed=0,,1"], "empty value between commas"),
        (["executor=local,ray"], "setting of the sweep and takes one value"),
        (["run_dir=x"], "run_dir is set by the sweep"),
        (["seed"], "expected key=value"),
        (["a..b=1"], "expected key=value"),
    ],
)
def test_bad_arguments_are_one_line(args, message):
    with pytest.raises(ConfigError, match=message):
        parse_args(args)


def test_a_sweep_file_holds_base_grid_and_settings(tmp_path):
    f = tmp_path / "sweep.yaml"
    f.write_text(
        "base: {env: toy, rounds: 3}\n"
        "grid: {sampler: [uniform, pfsp], env: {size: [4, 6]}, seed: [0, 1]}\n"
        "max_parallel: 2\n"
    )
    base, grid, settings = read_sweep_file(f)
    assert base == {"env": {"name": "toy"}, "rounds": 3}
    assert grid == {"sampler": ["uniform", "pfsp"], "env.size": [4, 6], "seed": [0, 1]}
    assert settings == {"max_parallel": 2}
    # the command line wins: an axis replaces the file's, a single value removes it
    plan = plan_sweep(["seed=5", "env.size=7,8", f"sweep_dir={tmp_path / 's'}"], f)
    assert plan.spec.grid == {"sampler": ["uniform", "pfsp"], "env.size": [7, 8]}
    assert [c.cfg.raw.seed for c in plan.cells] == [5] * 4
    assert plan.settings.max_parallel == 2
    run_cfg = tmp_path / "run.yaml"  # a plain run config file is a base; settings come out
    run_cfg.write_text("env: toy\nrounds: 2\nexecutor: ray\n")
    assert read_sweep_file(run_cfg) == (
        {"env": {"name": "toy"}, "rounds": 2},
        {},
        {"executor": "ray"},
    )
    bad = tmp_path / "bad.yaml"
    bad.write_text("base: {env: toy}\ngrid: {seed: 3}\n")
    with pytest.raises(ConfigError, match="grid.seed must be a non-empty list"):
        read_sweep_file(bad)
    bad.write_text("base: {env: toy}\ngrdi: {seed: [1]}\n")
    with pytest.raises(ConfigError, match="unknown key 'grdi'"):
        read_sweep_file(bad)


def test_run_names_are_readable_safe_and_unique():
    assert run_name({"sampler": "uniform", "seed": 0}) == "sampler-uniform_seed-0"
    assert run_name({}) == "run"
    assert (
        run_name({"algo.net_arch": [64, 64], "check_finite": False})
        == "algo.net_arch-64+64_check_finite-false"
    )
    odd = run_name({"env.module": "a/b c*:d", "x": "../.."})
    assert "/" not in odd and " " not in odd and "*" not in odd and not odd.startswith(".")
    assert odd == "env.module-a%2Fb%20c%2A%3Ad_x-..%2F.."
    long = run_name({"env.kwargs.name": "x" * 300})
    assert len(long) <= 120
    names = run_names([{"a": "x/y"}, {"a": "x%2Fy"}, {"a": "X/Y"}])  # same after escaping/case
    assert len({n.lower() for n in names}) == 3
    assert [list(c.values()) for c in expand({"a": [1, 2], "b": ["x", "y"]})] == [
        [1, "x"],
        [1, "y"],
        [2, "x"],
        [2, "y"],
    ]  # the first key varies slowest


def test_each_run_has_the_config_of_the_same_plain_run(tmp_path):
    plan = plan_sweep([*BASE, *GRID, f"sweep_dir={tmp_path / 's'}"])
    assert [c.name for c in plan.cells] == NAMES
    for cell, extra in zip(plan.cells, CELLS):
        plain = load_config([*BASE[:-1], *extra, f"run_dir={cell.cfg.run_dir}"])
        assert cell.cfg.as_dict() == plain.as_dict()
        assert cell.cfg.run_dir == (tmp_path / "s" / cell.name).absolute()


@pytest.mark.parametrize(
    "args, message",
    [
        (["sampler=uniform,bogus"], "in run seed-0_sampler-bogus of the sweep; 2 of 4 runs"),
        (["rouds=3"], "unknown config key 'rouds'"),
        (["seed=0,-1"], "bad value for seed: -1"),
        (["max_parallel=0"], "max_parallel"),
        (["executor=dask"], "executor"),
        (["threads=two"], "threads"),
        (["ray.adress=auto"], "ray.adress"),
    ],
)
def test_one_bad_value_fails_the_whole_sweep_and_creates_nothing(tmp_path, args, message):
    out = tmp_path / "s"
    res = spwrap_inproc("sweep", *BASE, "seed=0,1", *args, f"sweep_dir={out}")
    assert message in error_line(res)
    assert not out.exists()


def test_a_sweep_may_grow_its_rounds_but_not_change_its_grid(tmp_path):
    old = Sweep(tmp_path, {"env": {"name": "toy"}, "rounds": 2}, {"seed": [0, 1]})
    check_same_sweep(
        old,
        Sweep(
            tmp_path, {"env": {"name": "toy"}, "rounds": 5, "check_finite": False}, {"seed": [0, 1]}
        ),
    )
    for new, message in [
        (Sweep(tmp_path, {"env": {"name": "toy"}, "rounds": 1}, {"seed": [0, 1]}), "shrink"),
        (Sweep(tmp_path, {"env": {"name": "toy"}, "rounds": 2}, {"seed": [1, 0]}), "grid seed"),
        (
            Sweep(tmp_path, {"env": {"name": "toy"}, "rounds": 2}, {"seed": [0, 1]}, [], 2),
            "threads: 1 -> 2",
        ),
    ]:
        with pytest.raises(ConfigError, match=message):
            check_same_sweep(old, new)


def suicide(i: int) -> int:
    """A task for the executor test: task 1 kills its own process."""
    if i == 1:
        os.kill(os.getpid(), signal.SIGKILL)
    return i * 10


@pytest.mark.slow
def test_a_worker_that_dies_fails_only_its_own_task():
    results = dict(ProcessExecutor(2, threads=1).map(suicide, [0, 1, 2]))
    assert results[0] == 0 and results[2] == 20
    assert results[1] == TaskFailed("worker process died (killed by SIGKILL)")


# --- real sweeps -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def plain(tmp_path_factory):
    """The four cells as plain runs, with the sweep's one torch thread per run."""
    import torch

    root = tmp_path_factory.mktemp("plain")
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        for name, extra in zip(NAMES, CELLS):
            api.run([*BASE[:-1], *extra, f"run_dir={root / name}"])
    finally:
        torch.set_num_threads(before)
    return {n: versions(root / n) for n in NAMES}


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "s"
    res = api.sweep([*BASE, *GRID, f"sweep_dir={out}", "executor=local", "max_parallel=2"])
    return out, res


@pytest.mark.slow
def test_a_local_sweep_trains_every_run_as_a_plain_run(local_sweep, plain):
    out, res = local_sweep
    assert [(r.name, r.status, r.trained) for r in res.rows] == [(n, "done", True) for n in NAMES]
    assert archives(out) == plain  # the same bits as `spwrap run` with one torch thread
    spec = load_sweep(out)
    assert spec.grid == {"sampler": ["uniform", "latest"], "seed": [0, 1]}
    assert [(r.name, r.values) for r in spec.runs] == [
        (n, {"sampler": s, "seed": seed})
        for n, (s, seed) in zip(
            NAMES, [("uniform", 0), ("uniform", 1), ("latest", 0), ("latest", 1)]
        )
    ]
    status = json.loads((out / "status.json").read_text())
    assert {n: r["status"] for n, r in status["runs"].items()} == {n: "done" for n in NAMES}
    for name in NAMES:  # every cell is a normal run directory with its full config
        cfg = yaml.safe_load((out / name / "config.yaml").read_text())
        assert Path(cfg["run_dir"]) == (out / name).absolute()
        assert cfg["rounds"] == 2 and cfg["algo"]["n_epochs"] == 1


@pytest.mark.slow
def test_a_ray_sweep_gives_the_same_bits(tmp_path, local_sweep, plain):
    ray = pytest.importorskip("ray")
    out = tmp_path / "s"
    res = api.sweep([*BASE, *GRID, f"sweep_dir={out}", "executor=ray", "ray.num_cpus=2"])
    assert [r.status for r in res.rows] == ["done"] * 4
    assert archives(out) == plain == archives(local_sweep[0])
    assert not ray.is_initialized()  # the Ray started for the sweep is shut down


@pytest.mark.slow
def test_running_a_finished_sweep_again_trains_nothing(local_sweep, monkeypatch):
    out, _ = local_sweep
    before = {n: (phases(out / n), versions(out / n)) for n in NAMES}
    files = tree_hashes(out)
    import spwrap.sweep.driver

    def no_executor(*a, **k):
        raise AssertionError("an executor was started for a finished sweep")

    monkeypatch.setattr(spwrap.sweep.driver, "_executor", no_executor)
    res = api.sweep([*BASE, *GRID, f"sweep_dir={out}", "max_parallel=2"])
    assert [(r.status, r.trained) for r in res.rows] == [("done", False)] * 4
    assert {n: (phases(out / n), versions(out / n)) for n in NAMES} == before
    changed = {k for k, v in tree_hashes(out).items() if files.get(k) != v}
    assert changed <= {"status.json", "sweep.lock"}  # the driver's last word, its pid
    res = api.sweep([f"sweep_dir={out}"])  # sweep_dir= alone continues the stored sweep
    assert [(r.status, r.trained) for r in res.rows] == [("done", False)] * 4


@pytest.mark.slow
def test_a_sweep_dir_holding_another_sweep_is_refused(local_sweep):
    out, _ = local_sweep
    files = tree_hashes(out)
    res = spwrap_inproc("sweep", *BASE, "sampler=uniform,latest", "seed=0,1,2", f"sweep_dir={out}")
    assert "describes another sweep (grid seed: [0, 1] -> [0, 1, 2])" in error_line(res)
    res = spwrap_inproc("sweep", *BASE, *GRID, "rounds=1", f"sweep_dir={out}")
    assert "rounds: 2 -> 1 (a sweep's rounds may grow, not shrink)" in error_line(res)
    res = spwrap_inproc("sweep", *GRID, *BASE, "env.size=7", f"sweep_dir={out}")
    assert "base env.size: (unset) -> 7" in error_line(res)
    assert tree_hashes(out) == files


@pytest.mark.slow
def test_a_folder_holding_another_run_is_reported_not_trained(tmp_path, local_sweep):
    import shutil

    out = tmp_path / "s"
    shutil.copytree(local_sweep[0] / NAMES[1], out / "run")  # trained with seed=1
    files = tree_hashes(out)
    res = api.sweep([*BASE, "sampler=uniform", "seed=0", f"sweep_dir={out}"])
    [row] = res.rows
    assert row.status == "failed" and "holds another run than the sweep's run" in row.error
    assert "seed: 1 -> 0" in row.error
    assert {k: v for k, v in tree_hashes(out).items() if k.startswith("run/")} == files


def _children(pid: int) -> list[int]:
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow
def test_a_driver_killed_with_sigkill_loses_no_committed_phase(tmp_path, plain):
    out = tmp_path / "s"
    names = {"sampler-uniform": NAMES[0], "sampler-latest": NAMES[2]}  # the seed=0 cells
    args = [
        "sweep",
        "-q",
        *BASE,
        "sampler=uniform,latest",
        "seed=0",
        f"sweep_dir={out}",
        "max_parallel=2",
    ]
    proc = subprocess.Popen(
        [sys.executable, "-m", "spwrap.cli", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.time() + 120
    committed: dict[str, list[tuple]] = {}
    while time.time() < deadline and proc.poll() is None and not committed:
        for name in names:
            if (out / name / "run.db").is_file() and any(seq > 0 for seq, *_ in phases(out / name)):
                committed = {n: versions(out / n) for n in names if (out / n / "run.db").is_file()}
        time.sleep(0.05)
    workers = _children(proc.pid)
    assert proc.poll() is None, proc.communicate()[1]
    assert workers, "no worker process to orphan"
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    t = time.time()
    while any(_alive(w) for w in workers) and time.time() - t < 10:
        time.sleep(0.05)
    assert not any(_alive(w) for w in workers), "a worker outlived its driver"
    status = json.loads((out / "status.json").read_text())
    assert "running" in {r["status"] for r in status["runs"].values()}  # the driver's last word
    res = api.sweep([f"sweep_dir={out}", "max_parallel=2"])  # the truth is each run directory
    assert [r.status for r in res.rows] == ["done"] * 2
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == sorted(names)  # no duplicate
    for name, plain_name in names.items():
        seqs = [seq for seq, *_ in phases(out / name)]
        assert seqs == list(range(5))  # the initial versions, then 2 rounds x 2 teams
        got = dict(versions(out / name))
        for vid, sha in committed.get(name, []):
            if vid in got:  # a version of a committed phase keeps its hash
                assert got[vid] == sha
        assert versions(out / name) == plain[plain_name]  # as if never interrupted


FAULTY = """
import gymnasium as gym
import numpy as np
from pettingzoo import ParallelEnv


class Faulty(ParallelEnv):
    metadata = {"name": "sweep_faulty_v0"}

    def __init__(self, fault="ok", length=10, render_mode=None):
        self.fault, self.length = fault, length
        self.possible_agents = ["predator_0", "prey_0"]
        self.agents, self.t, self.render_mode = [], 0, render_mode

    def observation_space(self, agent):
        return gym.spaces.Box(-1.0, 1.0, (3,), np.float32)

    def action_space(self, agent):
        return gym.spaces.Discrete(2)

    def reset(self, seed=None, options=None):
        self.agents, self.t = list(self.possible_agents), 0
        return {a: np.zeros(3, np.float32) for a in self.agents}, {a: {} for a in self.agents}

    def step(self, actions):
        self.t += 1
        if self.fault == "step" and self.t == 5:
            raise ValueError("boom")
        done = self.t >= self.length
        obs = {a: np.full(3, self.t / self.length, np.float32) for a in self.agents}
        rew = {a: 0.1 if a == "predator_0" else -0.1 for a in self.agents}
        infos = {a: {} for a in self.agents}
        terms = {a: False for a in self.agents}
        truncs = {a: done for a in self.agents}
        if done:
            self.agents = []
        return obs, rew, terms, truncs, infos


def parallel_env(**kwargs):
    return Faulty(**kwargs)
"""


@pytest.mark.slow
def test_a_failing_run_and_a_run_in_use_leave_the_others_done(tmp_path):
    mods = tmp_path / "mods"
    mods.mkdir()
    (mods / "sweep_faulty_env.py").write_text(FAULTY)
    out = tmp_path / "s"
    held = out / "env.kwargs.fault-held"  # another process trains this one
    held.mkdir(parents=True)
    args = [
        "sweep",
        "-q",
        "env=pettingzoo",
        "env.module=sweep_faulty_env",
        "teams.predator=predator_0",
        "teams.prey=prey_0",
        "env.kwargs.fault=ok,step,held",
        *BASE[1:],
        f"sweep_dir={out}",
        "max_parallel=3",
    ]
    with RunLock(held):
        res = spwrap(*args, env={"PYTHONPATH": str(mods)})
    assert res.code == 1 and "Traceback" not in res.stderr, res.stderr[-3000:]
    line = res.stderr.strip().splitlines()[-1]  # after the progress lines, one error: line
    assert sum(ln.startswith("error: ") for ln in res.stderr.splitlines()) == 1
    assert line.startswith(
        "error: 1 of 3 runs failed (env.kwargs.fault-step): the others went on"
    ), line
    assert "1 run is in use by another process" in line
    assert (
        "failed: env.kwargs.fault-step: env raised ValueError('boom') in step() at step 5"
        in res.stderr
    )
    assert "in use: env.kwargs.fault-held:" in res.stderr
    status = json.loads((out / "status.json").read_text())["runs"]
    assert {n: r["status"] for n, r in status.items()} == {
        "env.kwargs.fault-ok": "done",
        "env.kwargs.fault-step": "failed",
        "env.kwargs.fault-held": "in use",
    }
    assert "ValueError('boom')" in status["env.kwargs.fault-step"]["error"]
    assert len(phases(out / "env.kwargs.fault-ok")) == 5
    assert not (held / "run.db").exists()  # a run in use is not touched


@pytest.mark.slow
def test_a_sweep_joins_a_running_ray_cluster_and_leaves_it_running(tmp_path, plain):
    """A cluster on one machine: ``ray start --head`` in its own process group (so nothing
    else's Ray is touched), the sweep joins it by address, its runs are written by the
    cluster's workers into a folder every "node" sees at the same path, the driver polls
    them, and the cluster outlives the sweep."""
    ray = pytest.importorskip("ray")
    import shutil
    import tempfile

    port = 6300 + os.getpid() % 500
    temp = tempfile.mkdtemp(prefix="spr-", dir="/tmp")  # Ray's socket paths must be short
    head = subprocess.Popen(
        [
            str(Path(sys.executable).parent / "ray"),
            "start",
            "--head",
            f"--port={port}",
            "--num-cpus=2",
            "--include-dashboard=false",
            "--disable-usage-stats",
            "--block",
            f"--temp-dir={temp}",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        out = tmp_path / "shared" / "s"
        args = [
            *BASE,
            "sampler=uniform,latest",
            "seed=0",
            f"sweep_dir={out}",
            "executor=ray",
            f"ray.address=127.0.0.1:{port}",
        ]
        deadline = time.time() + 60
        while True:  # the head takes a few seconds to accept drivers
            try:
                res = api.sweep(args)
                break
            except ConfigError:
                if time.time() > deadline or head.poll() is not None:
                    raise
                time.sleep(1)
        assert [r.status for r in res.rows] == ["done", "done"]
        assert versions(out / "sampler-uniform") == plain[NAMES[0]]
        assert versions(out / "sampler-latest") == plain[NAMES[2]]
        assert not ray.is_initialized() and head.poll() is None  # disconnected, not stopped
    finally:  # the head and what it started: its own process group, nothing else
        os.killpg(head.pid, signal.SIGTERM)
        try:
            head.wait(10)
        except subprocess.TimeoutExpired:
            pass
        try:
            os.killpg(head.pid, signal.SIGKILL)  # `ray start --block` leaves gcs_server up
        except ProcessLookupError:
            pass
        head.wait(10)
        shutil.rmtree(temp, ignore_errors=True)
