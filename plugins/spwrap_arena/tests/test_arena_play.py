"""An arena episode played from a run: its trajectory plot knows the arena's walls."""

from __future__ import annotations

from spwrap import api
from spwrap_arena.physics import ARENA_SIZE


def test_the_trajectory_of_an_arena_run_is_drawn_inside_its_walls(tmp_path):
    run = tmp_path / "arena"
    api.run(
        ["env=arena", "env.max_cycles=20", "rounds=1", "steps_per_round=64", "n_envs=1"]
        + ["algo.n_epochs=1", f"run_dir={run}"]
    )
    png = tmp_path / "t.png"
    rec = api.play(run, trajectory=png)
    assert rec.trajectory_bounds == [(0.0, ARENA_SIZE), (0.0, ARENA_SIZE)]
    assert rec.trajectory_plot == png and png.read_bytes()[:4] == b"\x89PNG"
    for x in rec.trajectory.values():  # every pose inside the walls the plot draws
        assert ((x[:, :2] >= 0) & (x[:, :2] <= ARENA_SIZE)).all()
