"""eval_every=k: the gauntlet during training, in metrics.csv, TensorBoard and run.db, its
matches in the cache that spwrap gauntlet reads, measured on resume when a run was killed
between a phase's commit and its gauntlet."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import yaml
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

import spwrap.training.online_gauntlet as og
from spwrap import api
from spwrap.storage.metrics import METRIC_FIELDS

TINY = ["env=toy", "steps_per_round=64", "algo.n_epochs=1", "env.randomize=true", "seed=3"]


def rows(run: Path) -> list[dict[str, str]]:
    with open(run / "metrics.csv") as f:
        return list(csv.DictReader(f))


def gauntlet_cells(run: Path) -> list[dict[str, str]]:
    return [{k: v for k, v in r.items() if k.startswith("gauntlet_")} for r in rows(run)]


def test_every_round_each_new_version_plays_the_gauntlet_that_spwrap_gauntlet_reads(tmp_path):
    run = tmp_path / "every"
    api.run([*TINY, "rounds=2", "eval_every=1", "eval_episodes=4", f"run_dir={run}"])
    table = rows(run)
    assert list(table[0]) == [*METRIC_FIELDS, "gauntlet_random", "gauntlet_still"]
    assert len(table) == 4 and all(
        0.0 <= float(v) <= 1.0 for c in gauntlet_cells(run) for v in c.values()
    )
    res = api.gauntlet(run, ["episodes=4"])  # the same matches: only the initial versions play
    assert res.played == 2 * 2 * 4  # 2 teams x 2 references x 4 episodes, of version 0
    for curve in res.curves:
        ours = [r for r in table if r["team"] == curve.team]
        for ref in curve.references:
            assert [float(r[f"gauntlet_{ref}"]) for r in ours] == curve.win[ref][1:]
    tb = EventAccumulator(str(run / "tb" / "predator-p0"))
    tb.Reload()
    seen = tb.Tags()["scalars"]
    assert "selfplay/gauntlet/random" in seen and "selfplay/gauntlet/still" in seen
    assert [e.value for e in tb.Scalars("selfplay/gauntlet/random")] == pytest.approx(
        [float(r["gauntlet_random"]) for r in table if r["team"] == "predator"]
    )


def test_eval_every_k_measures_the_last_round_of_each_stretch_and_none_without_it(tmp_path):
    run = tmp_path / "k2"
    api.run([*TINY, "rounds=3", "eval_every=2", "eval_episodes=2", f"run_dir={run}"])
    by_round = {(r["round"], r["team"]): r["gauntlet_random"] for r in rows(run)}
    assert {k for k, v in by_round.items() if v} == {("1", "predator"), ("1", "prey")}
    plain = tmp_path / "plain"
    api.run([*TINY, "rounds=1", f"run_dir={plain}"])
    assert list(rows(plain)[0]) == METRIC_FIELDS  # no eval_every: metrics.csv as before


def test_a_run_killed_before_a_gauntlet_measures_it_on_resume(tmp_path, monkeypatch):
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    args = [*TINY, "rounds=2", "eval_every=1", "eval_episodes=3"]
    api.run([*args, f"run_dir={whole}"])
    calls = {"n": 0}
    play = og.play

    def killed_on_the_third(*a, **kw):
        calls["n"] += 1
        if calls["n"] == 3:  # round 1, predator: its phase is committed, its gauntlet not
            raise KeyboardInterrupt
        return play(*a, **kw)

    monkeypatch.setattr(og, "play", killed_on_the_third)
    with pytest.raises(KeyboardInterrupt):
        api.run([*args, f"run_dir={cut}"])
    monkeypatch.setattr(og, "play", play)
    assert len(rows(cut)) == 2  # round 0 logged; round 1's predator committed, not logged
    api.resume(cut)
    assert gauntlet_cells(cut) == gauntlet_cells(whole)
    assert [r["version"] for r in rows(cut)] == [r["version"] for r in rows(whole)]


def test_eval_every_given_on_resume_measures_every_due_phase_already_trained(tmp_path):
    run = tmp_path / "later"
    api.run([*TINY, "rounds=1", f"run_dir={run}"])
    api.resume(run, ["rounds=2", "eval_every=1", "eval_episodes=2"])
    assert len(rows(run)) == 4 and all(c["gauntlet_random"] != "" for c in gauntlet_cells(run))
    assert yaml.safe_load((run / "config.yaml").read_text())["eval_every"] == 1


def test_the_gauntlet_does_not_change_what_a_run_learns(tmp_path):
    import sqlite3

    def hashes(run: Path) -> list[tuple[str, str]]:
        conn = sqlite3.connect(run / "run.db")
        try:
            return list(conn.execute("SELECT id, sha256 FROM versions ORDER BY id"))
        finally:
            conn.close()

    a, b = tmp_path / "with", tmp_path / "without"
    api.run([*TINY, "rounds=2", "eval_every=1", "eval_episodes=2", f"run_dir={a}"])
    api.run([*TINY, "rounds=2", f"run_dir={b}"])
    assert hashes(a) == hashes(b) and len(hashes(a)) == 6
