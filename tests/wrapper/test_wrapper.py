"""SelfPlayWrapper: a user's own SB3 loop over an mpe2 env leaves an ordinary run."""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import subprocess
import sys
from functools import partial
from pathlib import Path

import pytest
import torch as th
from stable_baselines3 import A2C, PPO
from stable_baselines3.common.logger import KVWriter, Logger
from typer.testing import CliRunner

from spwrap import SelfPlayWrapper, api
from spwrap.cli.root import app
from spwrap.errors import ConfigError, RunLockedError, RunStateError, SpwrapError
from spwrap.policies.freeze import FreezeError
from spwrap_mpe.simple_tag import module_name, simple_tag

SIMPLE_TAG = simple_tag()  # mpe2 1.2: simple_tag_v4, before: simple_tag_v3
TAG = module_name()

TEAMS = {"predator": "adversary_*", "prey": "agent_*"}
ENV_FN = partial(
    SIMPLE_TAG.parallel_env,
    num_good=1,
    num_adversaries=1,
    num_obstacles=0,
    max_cycles=25,
    continuous_actions=True,
)


@pytest.fixture(autouse=True)
def one_torch_thread():
    """The models here are tiny: one thread (as the trainer's threads=1) keeps them fast on a
    busy machine."""
    before = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(before)


def make_wrapper(run_dir: Path, sampler: str = "cyclic", **kw) -> SelfPlayWrapper:
    return SelfPlayWrapper(ENV_FN, TEAMS, sampler=sampler, run_dir=run_dir, n_envs=2, **kw)


def models(sp: SelfPlayWrapper) -> tuple[PPO, A2C]:
    pred = PPO("MlpPolicy", sp.vec_env("predator"), n_steps=32, batch_size=32, n_epochs=1, seed=0)
    prey = A2C("MlpPolicy", sp.vec_env("prey"), n_steps=8, seed=0)
    return pred, prey


def user_loop(run_dir: Path, rounds: int = 2) -> SelfPlayWrapper:
    """Both teams alternate: predator with PPO, prey with A2C, a version after each turn."""
    sp = make_wrapper(run_dir)
    pred, prey = models(sp)
    sp.add_version("predator", pred)
    sp.add_version("prey", prey)
    for _ in range(rounds):
        pred.learn(64)
        sp.add_version("predator", pred)
        prey.learn(64)
        sp.add_version("prey", prey)
    return sp


def rows(run_dir: Path, sql: str) -> list[tuple]:
    conn = sqlite3.connect(run_dir / "run.db")
    try:
        return conn.execute(sql).fetchall()
    finally:
        conn.close()


def test_user_loop_leaves_a_run_that_tournament_report_and_gauntlet_open(tmp_path):
    run = tmp_path / "mine"
    user_loop(run).close()
    versions = rows(run, "SELECT team, round, json_extract(metrics, '$.algo') FROM versions")
    assert sorted(versions) == sorted(
        [("predator", r, "ppo") for r in (-1, 0, 1)] + [("prey", r, "a2c") for r in (-1, 0, 1)]
    )
    cfg = (run / "config.yaml").read_text()
    assert f"{TAG}:parallel_env" in cfg and "pettingzoo" in cfg
    # The pick log shows the sampler: cyclic walks the archive in order, one step a pick.
    picks = rows(
        run, "SELECT opponent_version FROM picks WHERE team = 'prey' AND round = 0 ORDER BY id"
    )
    assert len(picks) >= 3
    walk = ["predator-p0-v0000", "predator-p0-v0001"]
    assert [p[0] for p in picks] == [walk[i % 2] for i in range(len(picks))]
    episodes = rows(run, "SELECT team, round, length, opponents FROM episodes")
    assert {(t, r) for t, r, _, _ in episodes} == {(t, r) for t in TEAMS for r in (0, 1)}
    assert all(length == 25 for _, _, length, _ in episodes)
    runner = CliRunner()
    res = runner.invoke(app, ["tournament", str(run), "episodes=1"])
    assert res.exit_code == 0, res.output
    assert json.loads((run / "evaluation" / "tournament.json").read_text())["matrices"]
    res = runner.invoke(app, ["report", str(run)])
    assert res.exit_code == 0, res.output
    assert "predator" in (run / "report.md").read_text()
    res = runner.invoke(app, ["gauntlet", str(run), "episodes=1"])
    assert res.exit_code == 0, res.output
    assert (run / "evaluation" / "gauntlet.json").is_file()


def test_open_continues_the_archive_and_the_sampler(tmp_path):
    run = tmp_path / "mine"
    sp = user_loop(run, rounds=1)
    position = sp.vec_env("prey").pool.samplers["predator"].state_dict()
    sp.close()
    sp = SelfPlayWrapper.open(run)
    try:
        with pytest.raises(RunLockedError):
            SelfPlayWrapper.open(run)  # one writer at a time
        assert sp.versions("predator") == ["predator-p0-v0000", "predator-p0-v0001"]
        assert sp.vec_env("prey").pool.samplers["predator"].state_dict() == position
        pred, prey = models(sp)
        pred.learn(64)
        assert sp.add_version("predator", pred) == "predator-p0-v0002"
        prey.learn(64)
        assert sp.add_version("prey", prey) == "prey-p0-v0002"
    finally:
        sp.close()
    assert rows(run, "SELECT max(round) FROM versions") == [(1,)]
    assert rows(run, "SELECT DISTINCT round FROM episodes ORDER BY round") == [(0,), (1,)]
    with pytest.raises(RunStateError, match="already holds a run"):
        make_wrapper(run)


class Capture(KVWriter):
    def __init__(self) -> None:
        self.dumps: list[dict] = []

    def write(self, key_values, key_excluded, step=0) -> None:
        self.dumps.append(dict(key_values))


def test_callback_saves_every_n_steps_and_logs_selfplay(tmp_path):
    sp = make_wrapper(tmp_path / "cb")
    try:
        pred, prey = models(sp)
        sp.add_version("prey", prey)
        capture = Capture()
        pred.set_logger(Logger(None, [capture]))
        cb = sp.callback("predator", save_every=64)
        pred.learn(256, callback=cb)  # rollouts of 32 steps x 2 copies
        assert len(cb.added) == 4 and sp.versions("predator") == cb.added
        assert rows(
            tmp_path / "cb", "SELECT DISTINCT round FROM versions WHERE team = 'predator'"
        ) == [(0,)]
        logged = {k for d in capture.dumps for k in d}
        for key in ("win_rate", "mean_ep_length", "episodes", "opponent_round/prey", "versions"):
            assert f"selfplay/{key}" in logged
        assert any(d.get("selfplay/mean_ep_length") == 25 for d in capture.dumps)
        with pytest.raises(ConfigError, match="does not train on"):
            prey.learn(16, callback=sp.callback("predator"))
    finally:
        sp.close()


def test_api_run_trains_an_env_fn_and_resumes(tmp_path):
    run = tmp_path / "trained"
    args = ["rounds=1", "steps_per_round=64", "n_envs=1", f"run_dir={run}", "algo.n_epochs=1"]
    summary = api.run(args, env_fn=ENV_FN, teams=TEAMS)
    assert summary["versions"] == 4
    cfg = api.load_run_config(run)
    assert cfg.env.name == "pettingzoo"
    assert cfg.env.params.module == f"{TAG}:parallel_env"
    assert cfg.env.params.kwargs["max_cycles"] == 25
    summary = api.resume(run, ["rounds=2"])
    assert summary["versions"] == 6 and summary["rounds"] == 2
    with pytest.raises(ConfigError, match="both name the env"):
        api.run(["env=toy", f"run_dir={tmp_path / 'x'}"], env_fn=ENV_FN, teams=TEAMS)


def test_a_policy_that_cannot_be_exported_gets_one_clear_error(tmp_path):
    sp = make_wrapper(tmp_path / "bad")
    try:
        leaky = PPO(
            "MlpPolicy",
            sp.vec_env("predator"),
            n_steps=32,
            policy_kwargs={"activation_fn": th.nn.LeakyReLU},
        )
        with pytest.raises(FreezeError) as err:
            sp.add_version("predator", leaky)
        msg = str(err.value)
        assert "\n" not in msg and "LeakyReLU" in msg and "MlpPolicy" in msg
        assert isinstance(err.value, SpwrapError)
        assert sp.versions("predator") == []
    finally:
        sp.close()


def test_training_before_the_opponent_has_a_version_says_what_to_do(tmp_path):
    sp = make_wrapper(tmp_path / "early")
    try:
        pred, _ = models(sp)
        with pytest.raises(RunStateError, match=r"sp.add_version\('prey', model\)"):
            pred.learn(64)
    finally:
        sp.close()


def test_runs_of_the_wrapper_and_of_the_trainer_do_not_mix(tmp_path):
    run = tmp_path / "mine"
    user_loop(run, rounds=1).close()
    with pytest.raises(RunStateError, match="SelfPlayWrapper.open"):
        api.resume(run, ["rounds=2"])
    trained = tmp_path / "trained"
    api.run(["env=toy", "rounds=1", "steps_per_round=64", f"run_dir={trained}"])
    with pytest.raises(RunStateError, match="spwrap resume"):
        SelfPlayWrapper.open(trained)


SCRIPT = """
from spwrap_mpe.simple_tag import simple_tag
from stable_baselines3 import PPO
from spwrap import SelfPlayWrapper


def make_env(render_mode=None):
    return simple_tag().parallel_env(num_obstacles=0, max_cycles=10, continuous_actions=True)


if __name__ == "__main__":
    with SelfPlayWrapper(make_env, {"predator": "adversary_*", "prey": "agent_*"},
                         run_dir="run", n_envs=1) as sp:
        for team in ("predator", "prey"):
            sp.add_version(team, PPO("MlpPolicy", sp.vec_env(team), n_steps=8))
"""


@pytest.mark.slow
def test_a_factory_of_the_script_trains_by_path_and_is_recorded_as_a_module(tmp_path):
    (tmp_path / "train.py").write_text(SCRIPT)
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    spwrap = [sys.executable, "-m", "spwrap.cli", "play", "run"]
    by_path = subprocess.run(
        [sys.executable, "train.py"], cwd=tmp_path, capture_output=True, text=True, env=env
    )
    assert by_path.returncode == 0, by_path.stderr
    assert "UnnamedEnvWarning" in by_path.stderr and "python -m MODULE" in by_path.stderr
    assert (
        "unnamed: env_fn 'make_env' is defined in train.py"
        in (tmp_path / "run" / "config.yaml").read_text()
    )
    refused = subprocess.run(spwrap, cwd=tmp_path, capture_output=True, text=True, env=env)
    assert refused.returncode == 1
    line = refused.stderr.strip()
    assert "\n" not in line and "env_fn=" in line and "env.module=MODULE:NAME" in line
    shutil.rmtree(tmp_path / "run")
    as_module = subprocess.run(
        [sys.executable, "-m", "train"], cwd=tmp_path, capture_output=True, text=True, env=env
    )
    assert as_module.returncode == 0, as_module.stderr
    assert "UnnamedEnvWarning" not in as_module.stderr
    assert "module: train:make_env" in (tmp_path / "run" / "config.yaml").read_text()
    play = subprocess.run(spwrap, cwd=tmp_path, capture_output=True, text=True, env=env)
    assert play.returncode == 0, play.stderr  # another process rebuilds the env by name
    assert "after 10 steps" in " ".join(play.stdout.split())


def test_the_competitive_sampler_plays_its_online_tournament_into_the_cache(tmp_path):
    run = tmp_path / "comp"
    sp = make_wrapper(run, sampler="competitive", sampler_params={"eval_episodes": 1})
    try:
        pred, prey = models(sp)
        sp.add_version("prey", prey)
        with pytest.raises(RunStateError, match=r"sp.add_version\('predator', model\)"):
            pred.learn(64)  # its tournament plays the predator's newest version
        sp.add_version("predator", pred)
        pred._last_obs = None  # SB3 resets at the next learn
        pred.learn(64)
        sp.add_version("predator", pred)
    finally:
        sp.close()
    assert rows(run, "SELECT count(*) FROM matches")[0][0] >= 1
    assert rows(run, "SELECT count(*) FROM picks WHERE team = 'predator'")[0][0] >= 2


KILLED = """
import sys
from functools import partial
from spwrap_mpe.simple_tag import simple_tag
from stable_baselines3 import PPO
from spwrap import SelfPlayWrapper

env_fn = partial(simple_tag().parallel_env, num_obstacles=0, max_cycles=10,
                 continuous_actions=True)
sp = SelfPlayWrapper(env_fn, {"predator": "adversary_*", "prey": "agent_*"},
                     run_dir=sys.argv[1], n_envs=1)
models = {t: PPO("MlpPolicy", sp.vec_env(t), n_steps=16, batch_size=16) for t in sp.teams}
for team, model in models.items():
    sp.add_version(team, model)
while True:  # killed from outside
    for team, model in models.items():
        model.learn(32, callback=sp.callback(team, save_every=16))
        print("versions", len(sp.versions(team)), flush=True)
"""


@pytest.mark.slow  # a subprocess that trains until it is killed
def test_a_wrapper_killed_at_any_moment_reopens(tmp_path):
    (tmp_path / "killed.py").write_text(KILLED)
    run = tmp_path / "run"
    proc = subprocess.Popen(
        [sys.executable, str(tmp_path / "killed.py"), str(run)],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            if line.startswith("versions") and int(line.split()[1]) >= 5:
                break
    finally:
        proc.kill()  # SIGKILL: no close, no flush, the lock dropped by the kernel
        proc.wait()
    sp = SelfPlayWrapper.open(run)  # verifies every version's hash
    try:
        trained = rows(run, "SELECT count(*) FROM versions WHERE round >= 0")[0][0]
        assert (run / "metrics.csv").read_text().count("\n") == trained + 1
        prey = PPO("MlpPolicy", sp.vec_env("prey"), n_steps=16, batch_size=16)
        prey.learn(16)
        n = len(sp.versions("prey"))
        assert sp.add_version("prey", prey) == f"prey-p0-v{n:04d}"
    finally:
        sp.close()
    leftovers = [p for p in (run / "archive").rglob("*") if ".tmp-" in p.name]
    assert not leftovers
