"""Parallel populations and evaluation on workers: ``executor=local|ray`` gives the run (and
the evaluation cache) that ``executor=null`` gives, bit for bit."""

from __future__ import annotations

import csv
import json
import os
import shutil
import textwrap

import numpy as np
import pytest
from runkit import Crash, CrashAfter, rows

from spwrap import api
from spwrap.config.schema import load_config
from spwrap.config.schema import run_identity as config_identity
from spwrap.errors import ConfigError, EnvError
from spwrap.storage.store import RunStore

# The competitive sampler reads committed data through its online tournament (the matches
# cache), pfsp through the learner's win statistics: both must see the same in both modes.
TINY = [
    "env=toy",
    "rounds=2",
    "steps_per_round=64",
    "algo.n_epochs=1",
    "population_size=2",
    "seed=0",
]
COMPETITIVE = [*TINY, "sampler=competitive", "sampler.eval_episodes=2"]

FACTS = {
    "versions": "SELECT id, team, population, idx, round, timesteps, sha256, path, metrics "
    "FROM versions ORDER BY id",
    "episodes": "SELECT round, team, population, learner_version, opponents, winner, length, "
    "returns, timesteps FROM episodes ORDER BY id",
    "picks": "SELECT round, team, population, learner_version, opponent_team, opponent_version "
    "FROM picks ORDER BY id",
}


def match_facts(run_dir) -> list[tuple]:
    """The match cache as its rows mean it (part ids depend on the order of the inserts)."""
    store = RunStore.reader(run_dir / "run.db")
    try:
        return sorted((m.key, m.env, m.seed, m.deterministic, m.results) for m in store.matches())
    finally:
        store.close()


def facts(run_dir) -> dict[str, list]:
    """Everything a run is, less wall-clock times and where it lies."""
    out = {k: rows(run_dir, q) for k, q in FACTS.items()}
    out["matches"] = match_facts(run_dir)
    phases = []
    for seq, rnd, team, pop, state in rows(
        run_dir, "SELECT seq, round, team, population, state FROM phases ORDER BY seq"
    ):
        state = json.loads(state)
        state.get("metrics", {}).pop("seconds", None)
        phases.append((seq, rnd, team, pop, state))
    out["phases"] = phases
    with open(run_dir / "metrics.csv") as f:
        out["metrics.csv"] = [
            {k: v for k, v in r.items() if k != "seconds"} for r in csv.DictReader(f)
        ]
    return out


def assert_same_run(a, b) -> None:
    fa, fb = facts(a), facts(b)
    for key in fa:
        assert fa[key] == fb[key], key
    assert len(fa["phases"]) == 1 + 2 * 2 * 2  # initial + rounds x teams x populations
    assert fa["matches"], "the competitive sampler played its online tournament"


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The run as executor=null trains it: in this process, one phase after another."""
    d = tmp_path_factory.mktemp("parallel") / "sequential"
    api.run([*COMPETITIVE, f"run_dir={d}"])
    return d


@pytest.fixture(scope="module")
def ray_cluster():
    """A real local Ray of 2 CPUs for this module (the executors join it, never stop it)."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    ray.shutdown()


# Both executors in the slow suite (CI runs it): each is a pool of processes that start
# torch, about 20 s of the default suite's 3 minutes.
@pytest.mark.slow
@pytest.mark.parametrize("executor", ["local", "ray"])
def test_parallel_populations_equal_the_sequential_run(reference, tmp_path, executor, request):
    if executor == "ray":
        request.getfixturevalue("ray_cluster")
    d = tmp_path / executor
    api.run([*COMPETITIVE, f"executor={executor}", "max_parallel=2", f"run_dir={d}"])
    assert_same_run(reference, d)
    # the committed checkpoints are the same files too (only the last of each learner kept)
    assert sorted(os.listdir(d / "learners")) == sorted(os.listdir(reference / "learners"))


@pytest.mark.slow
def test_a_parallel_run_killed_mid_way_resumes_to_the_same_run(reference, tmp_path):
    d = tmp_path / "killed"
    # killed after 3 phases: predator p0, p1 of round 0, then prey p0 (prey p1 was training)
    with pytest.raises(Crash):
        api.run([*COMPETITIVE, "executor=local", f"run_dir={d}"], reporter=CrashAfter(3))
    assert rows(d, "SELECT count(*) FROM phases") == [(4,)]
    api.resume(d, ["executor=local"])
    assert_same_run(reference, d)


def test_executor_keys_are_resumable_and_not_part_of_the_run(reference, tmp_path):
    plain = load_config(COMPETITIVE)
    ray = load_config(
        [
            *COMPETITIVE,
            "executor=ray",
            "max_parallel=3",
            "ray.address=auto",
            "ray.num_cpus_per_task=2",
        ]
    )
    assert config_identity(plain) == config_identity(ray)
    assert ray.raw.ray.num_cpus_per_task == 2.0 and ray.as_dict()["executor"] == "ray"
    d = tmp_path / "r"
    shutil.copytree(reference, d)
    api.resume(d, ["rounds=2", "executor=null", "max_parallel=2"])  # accepted, nothing to do
    with pytest.raises(ConfigError, match="'local', 'ray' or None"):
        load_config([*TINY, "executor=dask"])
    with pytest.raises(ConfigError, match="did you mean ray.address"):
        load_config([*TINY, "ray.adress=auto"])


def _cache(run_dir):
    return match_facts(run_dir)


# Both executors in the slow suite (CI runs it): each is a pool of processes that start
# torch, about 20 s of the default suite's 3 minutes.
@pytest.mark.slow
@pytest.mark.parametrize("executor", ["local", "ray"])
def test_a_tournament_on_workers_fills_the_cache_identically(
    reference, tmp_path, executor, request
):
    if executor == "ray":
        request.getfixturevalue("ray_cluster")
    here, there = tmp_path / "here", tmp_path / "there"
    for d in (here, there):
        shutil.copytree(reference, d)
    opts = ["every=1", "episodes=3"]
    a = api.tournament(here, opts)
    b = api.tournament(there, [*opts, f"executor={executor}", "max_parallel=2"])
    assert a.played == b.played > 0 and a.cached == b.cached and a.env_steps == b.env_steps
    assert _cache(here) == _cache(there)
    for ma, mb in zip(a.matrices, b.matrices):
        assert np.array_equal(ma.perf, mb.perf, equal_nan=True)
        assert np.array_equal(ma.length, mb.length, equal_nan=True)
    again = api.tournament(there, opts)  # in this process: everything from the cache
    assert again.played == 0 and again.cached == a.played + a.cached


@pytest.mark.slow
def test_a_crosstest_on_workers_gives_the_same_table(reference, tmp_path):
    runs = []
    for name, seed in (("a", 0), ("b", 1)):
        d = tmp_path / name
        api.run([*TINY, f"seed={seed}", f"run_dir={d}"])
        runs.append(d)
    copies = []
    for d in runs:
        shutil.copytree(d, tmp_path / f"{d.name}-copy")
        copies.append(tmp_path / f"{d.name}-copy")
    x = api.crosstest(runs, ["episodes=2"])
    y = api.crosstest(copies, ["episodes=2", "executor=local", "max_parallel=2"])
    assert x.played == y.played > 0
    assert np.array_equal(x.total, y.total)
    assert [v for _, v in x.ranking] == [v for _, v in y.ranking]
    for a, b in zip(runs, copies):
        assert _cache(a) == _cache(b)


FAULTY = """
import os
from spwrap.builtin.toy import ToyTag

class Faulty(ToyTag):
    def step(self, actions):
        if os.environ.get("SPWRAP_TEST_FAULT") == "1":
            raise RuntimeError("the test env broke")
        return super().step(actions)

def parallel_env(**kwargs):
    return Faulty(**kwargs)
"""


@pytest.mark.slow
def test_a_failing_worker_commits_nothing_of_its_phase_and_the_run_resumes(tmp_path, monkeypatch):
    mods = tmp_path / "mods"
    mods.mkdir()
    (mods / "spwrap_faulty_toy.py").write_text(textwrap.dedent(FAULTY))
    monkeypatch.syspath_prepend(str(mods))  # spawned workers inherit sys.path
    monkeypatch.setenv("SPWRAP_TEST_FAULT", "1")  # the driver never steps an env
    d = tmp_path / "r"
    args = [
        "env=pettingzoo",
        "env.module=spwrap_faulty_toy",
        "teams.predator=predator_*",
        "teams.prey=prey_*",
        *TINY[1:],
        "executor=local",
        f"run_dir={d}",
    ]
    with pytest.raises(EnvError) as err:
        api.run(args)
    line = str(err.value)
    assert "\n" not in line and "the test env broke" in line
    assert "in round 0, team predator (population 0)" in line and "spwrap resume" in line
    assert rows(d, "SELECT count(*) FROM phases") == [(1,)]  # the initial versions only
    monkeypatch.setenv("SPWRAP_TEST_FAULT", "0")
    summary = api.resume(d)
    assert summary["versions"] == 2 * 2 * (1 + 2)


@pytest.mark.slow
@pytest.mark.parametrize(
    "extra",
    [
        ["sampler=pfsp", "switch=rollout", "n_envs=2", "sampler.latest_ratio=0.3", "save_every=2"],
        [
            "algo=sac",
            "env.continuous=true",
            "algo.learning_starts=16",
            "algo.buffer_size=5000",
            "algo.batch_size=32",
        ],
        [
            "sampler=population",
            "sampler.scripted=still",
            "sampler.scripted_ratio=0.5",
            "population_size=3",
        ],
    ],
    ids=["pfsp-rollout", "sac", "population-scripted"],
)
def test_more_configs_train_the_same_in_parallel(tmp_path, extra):
    base = [a for a in TINY if not (a.startswith("algo.") and "algo=sac" in extra)]
    args = [*base, "rounds=3", *extra]
    api.run([*args, f"run_dir={tmp_path}/a"])
    api.run([*args, "executor=local", f"run_dir={tmp_path}/b"])
    fa, fb = facts(tmp_path / "a"), facts(tmp_path / "b")
    for key in fa:
        assert fa[key] == fb[key], key


def test_options_of_evaluation_workers_are_checked(reference):
    with pytest.raises(ConfigError, match="tournament: .*'local', 'ray' or None"):
        api.tournament(reference, ["executor=dask"])
    with pytest.raises(ConfigError, match="did you mean ray.address"):
        api.tournament(reference, ["ray.adress=auto"])
    from spwrap.evaluation.options import split_runs_and_options

    assert split_runs_and_options(["r1", "r2", "ray.address=auto", "episodes=2"]) == (
        ["r1", "r2"],
        ["ray.address=auto", "episodes=2"],
    )
