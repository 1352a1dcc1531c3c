from __future__ import annotations

import csv

import pytest
from runkit import Crash, CrashAfter, rows

from spwrap import api
from spwrap.errors import ConfigError, RunStateError, TeamSpecError
from spwrap.storage.store import RunStore

TINY = ["env=toy", "rounds=2", "steps_per_round=64", "algo.n_epochs=1", "seed=0"]


def test_run_creates_versions_episodes_metrics_and_logs(tmp_path):
    run_dir = tmp_path / "run"
    summary = api.run([*TINY, "save_every=2", f"run_dir={run_dir}"])
    assert summary["versions"] == 2 + 2 * 2 * 2
    versions = rows(run_dir, "SELECT id, team, round, timesteps FROM versions ORDER BY team, idx")
    assert [v[0] for v in versions if v[1] == "prey"] == [
        "prey-p0-v0000",
        "prey-p0-v0001",
        "prey-p0-v0002",
        "prey-p0-v0003",
        "prey-p0-v0004",
    ]
    assert [v[2] for v in versions if v[1] == "prey"] == [-1, 0, 0, 1, 1]
    assert [v[3] for v in versions if v[1] == "prey"] == [0, 32, 64, 96, 128]
    for v in versions:
        assert (run_dir / "archive" / v[1] / f"{v[0]}.safetensors").exists()
    episodes = rows(
        run_dir, "SELECT team, learner_version, opponent_version, winner, length FROM episodes"
    )
    assert len(episodes) == summary["episodes"] > 0
    for team, learner_v, opp_v, winner, length in episodes:
        assert learner_v.startswith(team) and not opp_v.startswith(team)
        assert winner in ("predator", "prey", None) and 1 <= length <= 20
    picks = rows(run_dir, "SELECT round, team, opponent_team, opponent_version FROM picks")
    assert picks and all(p[2] != p[1] and p[3].startswith(p[2]) for p in picks)
    with open(run_dir / "metrics.csv") as f:
        metrics = list(csv.DictReader(f))
    assert [(m["round"], m["team"]) for m in metrics] == [
        ("0", "predator"),
        ("0", "prey"),
        ("1", "predator"),
        ("1", "prey"),
    ]
    assert all(0.0 <= float(m["win_rate"]) <= 1.0 for m in metrics)
    assert (run_dir / "config.yaml").read_text().startswith("env:")
    assert any((run_dir / "tb" / "prey-p0").iterdir())


def test_round_zero_plays_version_zero(tmp_path):
    api.run([*TINY, "rounds=1", f"run_dir={tmp_path}/r"])
    opp = rows(
        tmp_path / "r", "SELECT DISTINCT opponent_version FROM episodes WHERE team = 'predator'"
    )
    assert opp == [("prey-p0-v0000",)]


def test_existing_run_dir_is_never_overwritten(tmp_path):
    api.run([*TINY, "rounds=1", f"run_dir={tmp_path}/r"])
    before = (tmp_path / "r" / "run.db").read_bytes()
    with pytest.raises(RunStateError, match="spwrap resume"):
        api.run([*TINY, f"run_dir={tmp_path}/r"])
    assert (tmp_path / "r" / "run.db").read_bytes() == before


def test_failed_setup_leaves_no_run_dir(tmp_path):
    with pytest.raises(TeamSpecError):
        api.run(
            ["env=toy", "teams.predator=predator_*", "teams.prey=nobody_*", f"run_dir={tmp_path}/r"]
        )
    assert not (tmp_path / "r").exists()
    with pytest.raises(ConfigError, match="sac"):
        api.run(["env=toy", "teams.prey.algo=sac", f"run_dir={tmp_path}/r"])
    assert not (tmp_path / "r").exists()
    # a folder that existed keeps what it had, and only that (a run starts only in a new or
    # an empty folder, hidden files aside: a folder with files of its own is refused)
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / ".notes").write_text("keep")
    with pytest.raises(ConfigError, match="sac"):
        api.run(["env=toy", "teams.prey.algo=sac", f"run_dir={tmp_path}/mine"])
    assert [p.name for p in (tmp_path / "mine").iterdir()] == [".notes"]
    (tmp_path / "mine" / "notes.txt").write_text("keep")
    with pytest.raises(RunStateError, match="not empty"):
        api.run(["env=toy", "rounds=1", f"run_dir={tmp_path}/mine"])
    assert sorted(p.name for p in (tmp_path / "mine").iterdir()) == [".notes", "notes.txt"]


def test_mixed_algorithms_per_team(tmp_path):
    summary = api.run(
        [
            "env=toy",
            "env.continuous=true",
            "rounds=1",
            "steps_per_round=64",
            "teams.prey.algo=sac",
            "teams.prey.algo.learning_starts=16",
            "teams.prey.algo.buffer_size=1000",
            f"run_dir={tmp_path}/r",
        ]
    )
    assert summary["versions"] == 4
    cfg = (tmp_path / "r" / "config.yaml").read_text()
    assert "name: sac" in cfg


def test_resume_continues_after_the_last_complete_phase(tmp_path):
    run_dir = tmp_path / "r"
    with pytest.raises(Crash):
        api.run([*TINY, "rounds=3", f"run_dir={run_dir}"], reporter=CrashAfter(3))
    assert len(rows(run_dir, "SELECT * FROM phases")) == 4  # initial + 3
    summary = api.resume(run_dir)
    assert summary["versions"] == 2 + 2 * 3
    phases = rows(run_dir, "SELECT round, team, seq FROM phases ORDER BY seq")
    assert [p[2] for p in phases] == list(range(7))
    assert [(p[0], p[1]) for p in phases[1:]] == [
        (0, "predator"),
        (0, "prey"),
        (1, "predator"),
        (1, "prey"),
        (2, "predator"),
        (2, "prey"),
    ]
    # the learner kept training from its checkpoint: timesteps keep growing
    ts = rows(run_dir, "SELECT timesteps FROM versions WHERE team='prey' ORDER BY idx")
    assert [t[0] for t in ts] == [0, 64, 128, 192]
    # an ended run resumed with more rounds trains them, and remembers them
    summary = api.resume(run_dir, ["rounds=4"])
    assert summary["versions"] == 2 + 2 * 4
    assert "rounds: 4" in (run_dir / "config.yaml").read_text()


def test_resume_discards_versions_of_an_unfinished_phase(tmp_path, monkeypatch):
    run_dir = tmp_path / "r"
    real = RunStore.complete_phase

    def failing(self, round, team, population, seq, *a, **k):
        if seq == 2:
            raise Crash()
        return real(self, round, team, population, seq, *a, **k)

    monkeypatch.setattr(RunStore, "complete_phase", failing)
    with pytest.raises(Crash):
        api.run([*TINY, f"run_dir={run_dir}"])
    # the prey's round-0 version was written, but its phase never committed
    assert ("prey-p0-v0001",) in rows(run_dir, "SELECT id FROM versions")
    monkeypatch.setattr(RunStore, "complete_phase", real)
    api.resume(run_dir)
    ids = [r[0] for r in rows(run_dir, "SELECT id FROM versions WHERE team='prey' ORDER BY idx")]
    assert ids == ["prey-p0-v0000", "prey-p0-v0001", "prey-p0-v0002"]
    assert len(rows(run_dir, "SELECT * FROM phases")) == 5


def test_resume_rejects_changes_and_non_runs(tmp_path):
    with pytest.raises(RunStateError, match="not a spwrap run"):
        api.resume(tmp_path)
    api.run([*TINY, "rounds=1", f"run_dir={tmp_path}/r"])
    with pytest.raises(ConfigError, match="resume can only change rounds"):
        api.resume(tmp_path / "r", ["seed=3"])


@pytest.mark.slow
def test_learners_actually_learn(tmp_path):
    """Against a bot that never moves, the predator must learn to walk to it."""
    api.run(
        [
            "env=toy",
            "sampler.scripted=still",
            "sampler.scripted_ratio=1.0",
            "rounds=3",
            "steps_per_round=2048",
            "n_envs=4",
            "seed=0",
            f"run_dir={tmp_path}/r",
        ]
    )
    with open(tmp_path / "r" / "metrics.csv") as f:
        wins = [float(m["win_rate"]) for m in csv.DictReader(f) if m["team"] == "predator"]
    assert wins[-1] >= 0.6 and wins[-1] > wins[0] + 0.3, wins
