"""The gauntlet: every version against fixed references, through the cached match engine."""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import pytest
from typer.testing import CliRunner

from spwrap import api
from spwrap.cli.root import app
from spwrap.errors import ConfigError
from spwrap.evaluation import commands
from spwrap.evaluation.engine.evalrun import EvalRun
from spwrap.evaluation.engine.references import RandomPolicy
from spwrap.evaluation.scoring import IdenticalEpisodes
from spwrap.storage.store import RunStore

runner = CliRunner()


@pytest.fixture(scope="module")
def base_run(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("gauntlet") / "base"
    api.run(["env=toy", "rounds=2", "steps_per_round=64", "seed=0", f"run_dir={d}"])
    return d


@pytest.fixture
def toy_run(base_run, tmp_path) -> Path:
    d = tmp_path / "run"
    shutil.copytree(base_run, d)
    return d


def gauntlet(run_dir: Path, *options: str):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdenticalEpisodes)
        return commands.gauntlet(run_dir, list(options))


def stored_players(run_dir: Path) -> list[dict]:
    store = RunStore.reader(run_dir / "run.db")
    try:
        return [m.players for m in store.matches()]
    finally:
        store.close()


def test_matches_are_cached_and_reused(toy_run):
    first = gauntlet(toy_run, "episodes=2")
    n_versions = {c.team: len(c.versions) for c in first.curves}
    n_refs = len(first.curves[0].references)
    assert first.played == 2 * n_refs * sum(n_versions.values()) and first.cached == 0
    again = gauntlet(toy_run, "episodes=2")
    assert (again.played, again.cached) == (0, first.played)
    assert again.as_dict()["teams"] == first.as_dict()["teams"]
    longer = gauntlet(toy_run, "episodes=3")  # only the third episode of each match is new
    assert (longer.played, longer.cached) == (first.played // 2, first.played)


def test_references_are_a_random_policy_and_the_packs_bots(toy_run):
    res = gauntlet(toy_run, "episodes=1")
    assert res.options["references"] == ["random", "still"]  # the toy pack ships "still"
    for c in res.curves:
        assert c.references == ["random", "still"]
        with EvalRun(toy_run) as run:
            assert [p.version for p in c.versions] == [v.id for v in run.versions(c.team)]
        assert all(len(c.win[r]) == len(c.versions) for r in c.references)
    players = stored_players(toy_run)
    refs = {
        (team, p["reference"]) for row in players for team, p in row.items() if "reference" in p
    }
    assert refs == {(t, r) for t in ("predator", "prey") for r in ("random", "still")}
    for row in players:  # a version of one team against a reference playing the other
        assert sum("reference" in p for p in row.values()) == 1
    only = gauntlet(toy_run, "episodes=1", "references=still", "every=2")
    assert only.options["references"] == ["still"] and only.played == 0  # all cached


def test_bad_references_are_one_line(toy_run):
    with pytest.raises(ConfigError, match="unknown reference 'stil'.*still"):
        commands.gauntlet(toy_run, ["references=stil"])
    res = runner.invoke(app, ["gauntlet", "-q", str(toy_run), "references=random,bot"])
    assert res.exit_code == 1
    assert res.output.count("\n") == 1 and "unknown reference 'bot'" in res.output


def test_env_overrides_change_the_cache_key(toy_run):
    base = gauntlet(toy_run, "episodes=1", "references=random")
    assert base.options["env"] == {"randomize": True}
    fixed = gauntlet(toy_run, "episodes=1", "references=random", "env.randomize=false")
    assert fixed.played == base.played and fixed.cached == 0
    assert gauntlet(toy_run, "episodes=1", "references=random").played == 0


def test_identical_episodes_notice_once_for_a_fixed_start_deterministic_match(toy_run):
    with pytest.warns(IdenticalEpisodes) as seen:
        commands.gauntlet(toy_run, ["episodes=3", "references=still", "env.randomize=false"])
    assert len(seen) == 1 and "env.randomize=true" in str(seen[0].message)
    res = runner.invoke(
        app,
        ["gauntlet", "-q", str(toy_run), "episodes=3", "references=still", "env.randomize=false"],
    )
    assert res.exit_code == 0, res.output
    assert [ln for ln in res.stderr.splitlines() if ln.startswith("warning:")] == [
        f"warning: {seen[0].message}"
    ]


def test_outputs_json_figures_and_table(toy_run):
    res = runner.invoke(app, ["gauntlet", "-q", str(toy_run), "episodes=2"])
    assert res.exit_code == 0, res.output
    assert "vs random" in res.stdout and "vs still" in res.stdout and "v2 r1" in res.stdout
    saved = json.loads((toy_run / "evaluation" / "gauntlet.json").read_text())
    assert set(saved["teams"]) == {"predator", "prey"}
    prey = saved["teams"]["prey"]
    assert len(prey["references"]["still"]["win_rate"]) == len(prey["versions"]) == 3
    assert all(0.0 <= x <= 1.0 for r in prey["references"].values() for x in r["win_rate"])
    for team in ("predator", "prey"):
        png = toy_run / "figures" / f"gauntlet_{team}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list((toy_run / "evaluation").glob(".*tmp*"))


def test_random_reference_outcomes_do_not_depend_on_batching(toy_run, tmp_path):
    other = tmp_path / "other"
    shutil.copytree(toy_run, other)
    a = gauntlet(toy_run, "episodes=4", "references=random", "n_envs=1")
    b = gauntlet(other, "episodes=4", "references=random", "n_envs=64")
    assert a.as_dict()["teams"] == b.as_dict()["teams"]


def test_random_policy_is_seeded_and_in_the_space():
    import gymnasium as gym
    import numpy as np

    box = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    a = RandomPolicy(box, 3).act(np.zeros((5, 4)), deterministic=True)
    assert a.shape == (5, 2) and box.contains(a[0]) and not np.allclose(a[0], a[1])
    assert np.array_equal(a, RandomPolicy(box, 3).act(np.zeros((5, 4))))
    disc = RandomPolicy(gym.spaces.Discrete(3, start=1), 0).act(np.zeros((50, 1)))
    assert set(disc.tolist()) == {1, 2, 3}


def test_arena_gauntlet_plays_its_bots(tmp_path):
    d = tmp_path / "arena"
    train = ["env=arena", "env.max_cycles=50", "rounds=1", "steps_per_round=64", "n_envs=1"]
    api.run([*train, "seed=0", f"run_dir={d}"])
    res = gauntlet(d, "episodes=1", "env.max_cycles=60")
    assert res.options["references"] == ["random", "pursuit", "evasion"]
    assert res.options["env"] == {"randomize": True, "max_cycles": 60}
    # two versions of each team, each against random and the bot made for the other team
    assert res.played == 2 * 2 * 2
    refs = {c.team: c.references for c in res.curves}
    assert refs == {"predator": ["random", "evasion"], "prey": ["random", "pursuit"]}
    assert gauntlet(d, "episodes=1", "env.max_cycles=60").played == 0


def test_the_report_includes_the_gauntlet(toy_run):
    out = toy_run / "report"
    before = commands.report([toy_run], ["episodes=1", f"out={out}"])
    md = before.markdown.read_text()
    assert "## Gauntlet" in md and "No gauntlet yet: spwrap gauntlet" in md
    gauntlet(toy_run, "episodes=2")
    res = commands.report([toy_run], ["episodes=1", f"out={out}"])
    md = res.markdown.read_text()
    assert "No gauntlet yet" not in md and "| prey version | vs random | vs still |" in md
    assert toy_run / "figures" / "gauntlet_prey.png" in res.figures


@pytest.mark.slow
def test_on_workers_the_same_results_and_cache_rows(toy_run, tmp_path):
    other = tmp_path / "other"
    shutil.copytree(toy_run, other)
    here = gauntlet(toy_run, "episodes=3", "env.max_cycles=9")
    there = gauntlet(other, "episodes=3", "env.max_cycles=9", "executor=local", "max_parallel=2")
    assert there.played == here.played > 0
    assert there.as_dict()["teams"] == here.as_dict()["teams"]

    def rows(run_dir: Path) -> list[str]:  # the players of each stored match, run dir aside
        return sorted(
            json.dumps({t: {k: v for k, v in p.items() if k != "run"} for t, p in row.items()})
            for row in stored_players(run_dir)
        )

    assert rows(other) == rows(toy_run)
