"""The engine's batched path equals its per-copy path on the arena, step by step."""

from __future__ import annotations

import numpy as np
import pytest

from spwrap.env.copies import FixedOpponents
from spwrap.env.vec.batched import BatchedSelfPlayVecEnv
from spwrap.env.vec.selfplay import SelfPlayVecEnv
from spwrap_arena.batched import BatchedArena
from spwrap_arena.env import ArenaEnv
from spwrap_arena.plugin import ArenaPack

TEAMS = {"predator": ["predator_*"], "prey": ["prey_*"]}


class Chaser:
    """Deterministic opponent: turns toward the brightest camera sector (any team)."""

    def act(self, obs, deterministic=False):
        cam = obs[:, 8:16]
        left = cam[:, :4].sum(axis=1) - cam[:, 4:].sum(axis=1)
        return np.stack([0.6 - 0.4 * np.tanh(left), 0.6 + 0.4 * np.tanh(left)], axis=1)


@pytest.mark.parametrize("learner, n_pred, n_prey", [("prey", 1, 1), ("predator", 2, 2)])
def test_batched_vec_env_equals_per_copy_vec_env(learner, n_pred, n_prey):
    params = dict(
        n_predators=n_pred, n_prey=n_prey, max_cycles=60, randomize=True, min_separation=300.0
    )
    pool = FixedOpponents({t: Chaser() for t in TEAMS if t != learner})
    single = SelfPlayVecEnv([lambda: ArenaEnv(**params)] * 4, TEAMS, learner, pool)
    batched = BatchedSelfPlayVecEnv(BatchedArena(4, **params), TEAMS, learner, pool)
    assert single.num_envs == batched.num_envs
    single.seed(11)
    batched.seed(11)
    np.testing.assert_allclose(single.reset(), batched.reset(), atol=1e-6)
    rng = np.random.default_rng(0)
    finished = 0
    for _ in range(200):
        actions = rng.uniform(-1, 1, (single.num_envs, 2)).astype(np.float32)
        o1, r1, d1, i1 = single.step(actions)
        o2, r2, d2, i2 = batched.step(actions)
        np.testing.assert_allclose(o1, o2, atol=1e-5)
        np.testing.assert_allclose(r1, r2)
        np.testing.assert_array_equal(d1, d2)
        for a, b, done in zip(i1, i2, d1):
            if done:
                finished += 1
                np.testing.assert_allclose(
                    a["terminal_observation"], b["terminal_observation"], atol=1e-5
                )
                assert a["TimeLimit.truncated"] == b["TimeLimit.truncated"]
                for key in ("winner", "length", "opponents", "agent_return"):
                    assert a["outcome"][key] == pytest.approx(b["outcome"][key])
    assert finished >= 4


def test_trainer_uses_the_batched_core(tmp_path):
    from spwrap import api
    from spwrap.config.schema import load_config
    from spwrap.training.trainer import Trainer

    cfg = load_config(
        [
            "env=arena",
            "env.max_cycles=50",
            "n_envs=8",
            "rounds=1",
            "steps_per_round=128",
            "algo.n_epochs=1",
            f"run_dir={tmp_path}/a",
        ]
    )
    trainer = Trainer(cfg)
    trainer.build()
    assert all(isinstance(s.venv, BatchedSelfPlayVecEnv) for s in trainer.seats.values())
    trainer.close()
    summary = api.run(
        [
            "env=arena",
            "env.max_cycles=50",
            "n_envs=8",
            "rounds=1",
            "steps_per_round=512",
            "algo.n_epochs=1",
            f"run_dir={tmp_path}/b",
        ]
    )
    assert summary["versions"] == 4 and summary["episodes"] > 0
    cfg = load_config(
        ["env=arena", "batched=false", "n_envs=2", "rounds=1", f"run_dir={tmp_path}/c"]
    )
    trainer = Trainer(cfg)
    trainer.build()
    assert all(isinstance(s.venv, SelfPlayVecEnv) for s in trainer.seats.values())
    trainer.close()


def test_pack_offers_a_batched_core():
    pack = ArenaPack()
    core = pack.make_batched_env(pack.params({"n_prey": 2}), 3)
    assert core.n_copies == 3 and core.agents == ["predator_0", "prey_0", "prey_1"]
