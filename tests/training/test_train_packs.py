"""Every shipped robot pack trains end to end with PPO and with SAC."""

from __future__ import annotations

import sqlite3

import pytest

from spwrap import api


@pytest.mark.parametrize("algo", ["ppo", "sac"])
@pytest.mark.parametrize("env", ["arena", "drones", "mpe_tag"])
def test_pack_trains_end_to_end(tmp_path, env, algo):
    extra = (
        ["algo.n_epochs=1"]
        if algo == "ppo"
        else ["algo.learning_starts=16", "algo.buffer_size=2000"]
    )
    summary = api.run(
        [
            f"env={env}",
            f"algo={algo}",
            "env.max_cycles=20",
            "rounds=1",
            "steps_per_round=64",
            "n_envs=2",
            *extra,
            f"run_dir={tmp_path}/r",
        ]
    )
    assert summary["versions"] == 4
    conn = sqlite3.connect(tmp_path / "r" / "run.db")
    winners = [w for (w,) in conn.execute("SELECT winner FROM episodes")]
    conn.close()
    assert winners and set(winners) <= {"predator", "prey", None}
