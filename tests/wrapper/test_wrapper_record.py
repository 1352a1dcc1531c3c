"""What a SelfPlayWrapper run records and logs: only the wrapper's settings and the user's
models as SB3 keeps them, the online Elo as the trainer computes it, the trainer's
TensorBoard names, and SB3's own progress bar working over its VecEnvs."""

from __future__ import annotations

import csv
import json
from functools import partial
from pathlib import Path

import pytest
import torch as th
import yaml
from stable_baselines3 import A2C, PPO
from stable_baselines3.common.logger import KVWriter, Logger

from spwrap import SelfPlayWrapper, api
from spwrap.evaluation.ratings.elo import OnlineElo
from spwrap.storage.run_writer import TB_KEYS
from spwrap.storage.store import RunStore
from spwrap.storage.wrapper_run import WRAPPER_KEYS
from spwrap_mpe.simple_tag import simple_tag

TEAMS = {"predator": "adversary_*", "prey": "agent_*"}
ENV_FN = partial(
    simple_tag().parallel_env,
    num_good=1,
    num_adversaries=1,
    num_obstacles=0,
    max_cycles=25,
    continuous_actions=True,
)


@pytest.fixture(autouse=True)
def one_torch_thread():
    before = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(before)


class Capture(KVWriter):
    def __init__(self) -> None:
        self.dumps: list[dict] = []

    def write(self, key_values, key_excluded, step=0) -> None:
        self.dumps.append(dict(key_values))


def train(run: Path, rounds: int = 2, progress_bar: bool = False):
    """PPO predators and A2C prey take turns through ``sp.callback``; returns the wrapper
    (open) and the selfplay keys each model logged."""
    sp = SelfPlayWrapper(ENV_FN, TEAMS, sampler="uniform", run_dir=run, n_envs=2)
    pred = PPO(
        "MlpPolicy",
        sp.vec_env("predator"),
        n_steps=32,
        batch_size=32,
        n_epochs=1,
        gamma=0.9,
        seed=0,
    )
    prey = A2C("MlpPolicy", sp.vec_env("prey"), n_steps=8, learning_rate=1e-3, seed=0)
    logs = {"predator": Capture(), "prey": Capture()}
    pred.set_logger(Logger(None, [logs["predator"]]))
    prey.set_logger(Logger(None, [logs["prey"]]))
    sp.add_version("predator", pred)
    sp.add_version("prey", prey)
    for _ in range(rounds):
        pred.learn(64, callback=sp.callback("predator", save_every=64), progress_bar=progress_bar)
        prey.learn(
            64,
            callback=sp.callback("prey", save_every=64),
            progress_bar=progress_bar,
            log_interval=1,
        )
    keys = {
        t: {k for d in c.dumps for k in d if k.startswith("selfplay/")} for t, c in logs.items()
    }
    return sp, keys


def test_sb3_progress_bar_works_over_the_wrappers_vec_env(tmp_path, capsys):
    sp, _ = train(tmp_path / "bar", rounds=1, progress_bar=True)
    try:
        assert len(sp.versions("predator")) == 2 and len(sp.versions("prey")) == 2
    finally:
        sp.close()


def test_the_run_records_the_wrappers_settings_and_the_users_models_only(tmp_path):
    run = tmp_path / "honest"
    sp, _ = train(run, rounds=1)
    sp.close()
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    assert set(cfg) == set(WRAPPER_KEYS)
    assert cfg["n_envs"] == 2 and cfg["sampler"]["name"] == "uniform"
    assert cfg["teams"] == {
        "predator": {"agents": ["adversary_*"]},
        "prey": {"agents": ["agent_*"]},
    }
    text = (run / "config.yaml").read_text()
    for trainer_key in ("rounds", "steps_per_round", "n_epochs", "gamma", "algo"):
        assert f"{trainer_key}:" not in text
    store = RunStore.reader(run / "run.db")
    try:
        versions = store.versions()
    finally:
        store.close()
    models = {v.team: v.metrics["model"] for v in versions}
    assert models["predator"]["class"] == "stable_baselines3.ppo.ppo.PPO"
    assert models["predator"]["policy"] == "ActorCriticPolicy"
    hp = models["predator"]["hyperparameters"]
    assert hp["n_steps"] == 32 and hp["gamma"] == 0.9 and hp["n_epochs"] == 1
    assert hp["clip_range"] == 0.2  # a schedule, at its value
    assert "env" not in hp and "verbose" not in hp
    assert models["prey"]["class"] == "stable_baselines3.a2c.a2c.A2C"
    assert models["prey"]["hyperparameters"]["learning_rate"] == 1e-3
    # The run reopens (its recorded config is its identity) and the report shows the models.
    SelfPlayWrapper.open(run).close()
    res = api.report([str(run)], ["episodes=1"])
    md = Path(res.markdown).read_text()
    assert "Made by SelfPlayWrapper" in md and "PPO (ActorCriticPolicy)" in md
    assert "A2C (ActorCriticPolicy)" in md and "gamma=0.9" in md
    assert "steps_per_round" not in md


def test_online_elo_is_the_trainers_over_the_stored_episodes(tmp_path):
    run = tmp_path / "elo"
    sp, keys = train(run, rounds=2)
    ratings = {t: sp.elo(t) for t in TEAMS}
    sp.close()
    # Replayed by the trainer's OnlineElo from run.db: each version starts at the rating
    # its metrics hold, the learners at 1000, every stored episode one game.
    store = RunStore.reader(run / "run.db")
    try:
        versions, episodes = store.versions(), store.episodes()
    finally:
        store.close()
    assert episodes
    replay = OnlineElo()
    replay.versions = {v.id: v.metrics["elo"] for v in versions}
    for e in episodes:
        team = e["team"]
        replay.record_outcome(f"{team}-p0", team, json.loads(e["opponents"]), e["winner"])
    assert {t: replay.rating(f"{t}-p0") for t in TEAMS} == pytest.approx(ratings)
    with open(run / "metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert rows and all(r["elo"] != "" for r in rows)
    assert {"selfplay/elo", "selfplay/round"} <= keys["predator"]
    # Reopened, the wrapper goes on from the same ratings.
    sp = SelfPlayWrapper.open(run)
    try:
        assert {t: sp.elo(t) for t in TEAMS} == pytest.approx(ratings)
    finally:
        sp.close()


def test_wrapper_and_trainer_log_the_same_tensorboard_names(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    sp, keys = train(tmp_path / "tb", rounds=1)
    sp.close()
    trained = tmp_path / "trained"
    api.run(["env=toy", "rounds=1", "steps_per_round=64", "algo.n_epochs=1", f"run_dir={trained}"])
    tags: set[str] = set()
    for folder in (trained / "tb").iterdir():
        acc = EventAccumulator(str(folder))
        acc.Reload()
        tags |= {t for t in acc.Tags()["scalars"] if t.startswith("selfplay/")}
    assert tags == {f"selfplay/{k}" for k in TB_KEYS} | {"selfplay/round"}
    assert tags <= keys["predator"] and tags <= keys["prey"]
