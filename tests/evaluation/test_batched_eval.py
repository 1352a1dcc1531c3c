"""Evaluation on a pack's batched core: the same outcomes as the per-copy path, cached
apart from it (tiny arena runs, short episodes)."""

from __future__ import annotations

import dataclasses
import json
import shutil
import warnings
from itertools import product
from pathlib import Path

import numpy as np
import pytest

from spwrap import api
from spwrap.env.batched import apply as batched_wrapping
from spwrap.env.wrappers import parse_wrappers
from spwrap.errors import EnvError
from spwrap.evaluation import commands
from spwrap.evaluation.engine import runner
from spwrap.evaluation.engine.evalrun import EvalRun
from spwrap.evaluation.engine.match_types import MatchSpec
from spwrap.evaluation.engine.runner import MatchRunner
from spwrap.evaluation.options import TournamentOptions, parse_options
from spwrap.evaluation.scoring import IdenticalEpisodes
from spwrap.storage.store import RunStore
from spwrap_arena.batched import BatchedArena
from spwrap_arena.plugin import ArenaPack

ENV = {"randomize": True, "max_cycles": 120}


@pytest.fixture(scope="module")
def base_run(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("batched_eval") / "arena"
    train = ["env=arena", "env.max_cycles=50", "rounds=1", "steps_per_round=64", "n_envs=1"]
    api.run([*train, "algo.n_epochs=1", "seed=0", f"run_dir={d}"])
    return d


@pytest.fixture
def arena_run(base_run, tmp_path) -> Path:
    d = tmp_path / "run"
    shutil.copytree(base_run, d)
    return d


def all_specs(run: EvalRun, episodes: int, deterministic: bool = True) -> list[MatchSpec]:
    """Every version and the bots of each team against every other: catches and escapes."""
    preds = [run.player(v) for v in run.versions("predator")]
    preys = [run.player(v) for v in run.versions("prey")]
    preds.append(run.reference_player("predator", "pursuit"))
    preys.append(run.reference_player("prey", "evasion"))
    preys.append(run.reference_player("prey", "random"))
    return [MatchSpec((a, b), episodes, 5, deterministic) for a, b in product(preds, preys)]


def outcomes(results) -> list[list[tuple]]:
    return [[(o.winner, o.length, o.returns) for o in r.outcomes] for r in results]


def assert_same(a: list[list[tuple]], b: list[list[tuple]]) -> None:
    assert [[o[:2] for o in m] for m in a] == [[o[:2] for o in m] for m in b]
    for ma, mb in zip(a, b):
        for oa, ob in zip(ma, mb):
            assert oa[2].keys() == ob[2].keys()
            assert all(abs(oa[2][t] - ob[2][t]) <= 1e-4 for t in oa[2])


def play(run: EvalRun, specs, n_envs: int, batched: bool) -> list[list[tuple]]:
    r = MatchRunner(run.env, n_envs, batched=batched)
    out = outcomes(r.play(specs, [run], save=False))
    assert r.on_core is batched
    return out


def test_deterministic_matches_agree_with_the_per_copy_path(base_run):
    with EvalRun(base_run, env=ENV) as run:
        specs = all_specs(run, 4)
        per_copy = play(run, specs, 8, batched=False)
        on_core = play(run, specs, 8, batched=True)
    assert_same(on_core, per_copy)
    winners = {o[0] for m in per_copy for o in m}
    assert winners == {"predator", "prey"}  # catches and escapes both compared
    assert len({o[1] for m in per_copy for o in m}) > 3  # random starts: lengths differ


def test_stochastic_episodes_do_not_depend_on_what_shares_their_batch(base_run):
    with EvalRun(base_run, env=ENV) as run:
        specs = all_specs(run, 3, deterministic=False)
        wide = play(run, specs, 64, batched=True)
        narrow = play(run, specs, 3, batched=True)
        assert wide == narrow  # bit for bit: each episode draws from its own generators
        assert_same(wide, play(run, specs, 5, batched=False))


def stored(run_dir: Path) -> list[tuple[str, str]]:
    store = RunStore.reader(run_dir / "run.db")
    try:
        return [(m.key, m.env) for m in store.matches()]
    finally:
        store.close()


def test_the_paths_are_cached_apart_and_per_copy_keys_are_unchanged(arena_run):
    with EvalRun(arena_run, env=ENV) as run:
        specs = all_specs(run, 2)[:3]
        first = MatchRunner(run.env, 8).play(specs, [run])
        assert [r.played for r in first] == [2, 2, 2]
        assert all("batched" in json.loads(env).get("path", "") for _, env in stored(arena_run))
        again = MatchRunner(run.env, 8).play(specs, [run])
        assert [r.played for r in again] == [0, 0, 0]
        per_copy = MatchRunner(run.env, 8, batched=False)
        assert per_copy.fingerprint == run.env.fingerprint  # the key per-copy rows always had
        assert "path" not in json.loads(run.env.fingerprint)
        played = per_copy.play(specs, [run])
        assert [r.played for r in played] == [2, 2, 2]
        keys = {k for k, _ in stored(arena_run)}
        assert {s.key(run.env.fingerprint) for s in specs} <= keys and len(keys) == 6
        assert [r.played for r in MatchRunner(run.env, 8, batched=False).play(specs, [run])] == [
            0,
            0,
            0,
        ]
        assert_same(outcomes(again), outcomes(played))


def tournament(run_dir: Path, *options: str):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdenticalEpisodes)
        return commands.tournament(run_dir, ["episodes=2", "env.max_cycles=60", *options])


def test_a_tournament_plays_on_the_core_and_a_second_plays_nothing(arena_run):
    first = tournament(arena_run)
    assert first.played > 0 and tournament(arena_run).played == 0
    assert {json.loads(env).get("path") for _, env in stored(arena_run)} == {"batched"}


def test_batched_false_forces_per_copy(base_run, monkeypatch):
    assert parse_options([], TournamentOptions, "tournament").batched is True
    assert parse_options(["batched=false"], TournamentOptions, "tournament").batched is False

    def refused(*args, **kwargs):
        raise AssertionError("played on the batched core")

    monkeypatch.setattr(runner, "play_batched_episodes", refused)
    with EvalRun(base_run, env=ENV) as run:
        r = MatchRunner(run.env, 4, batched=False)
        [res] = r.play(all_specs(run, 1)[:1], [run], save=False)
        assert not r.on_core and len(res.outcomes) == 1 and r.env_steps > 0


def test_a_wrapper_without_a_batched_equivalent_plays_per_copy(base_run, capsys):
    with EvalRun(base_run, env=ENV) as run:
        env = dataclasses.replace(run.env, wrappers=tuple(parse_wrappers("black_death_v3")))
        batched_wrapping._NOTICED.clear()
        r = MatchRunner(env, 4)
        assert not r.on_core and r.fingerprint == env.fingerprint
        assert not MatchRunner(env, 4).on_core  # the notice once per process
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "black_death_v3" in err and "per-copy envs" in err


class _NaNCore(BatchedArena):
    """Observations of prey_0 in copy 1 turn NaN at step 3."""

    def step(self, actions):
        out = super().step(actions)
        obs = out.obs.copy()
        if self.steps[1] == 3:
            obs[1, 1, 0] = np.nan
        return out._replace(obs=obs)


class _NaNPack(ArenaPack):
    def make_batched_env(self, params, n):
        return _NaNCore(n, **params.env_kwargs())


def test_a_nonfinite_observation_names_copy_step_match_and_episode(base_run):
    with EvalRun(base_run, env=ENV) as run:
        env = dataclasses.replace(run.env, pack=_NaNPack())
        specs = all_specs(run, 2)[:1]
        with pytest.raises(EnvError) as info:
            MatchRunner(env, 4).play(specs, [run], save=False)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith("observation of prey_0 is NaN at step 3 of copy 1, in the match")
    assert msg.endswith("episode 1 (seed 6)")
    assert specs[0].players[0].version in msg


def test_a_gauntlet_plays_its_bots_on_the_core(arena_run, monkeypatch):
    calls = []
    real = runner.play_batched_episodes

    def spy(*args, **kwargs):
        calls.append(len(args[0].episodes))
        return real(*args, **kwargs)

    monkeypatch.setattr(runner, "play_batched_episodes", spy)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdenticalEpisodes)
        res = commands.gauntlet(arena_run, ["episodes=2", "env.max_cycles=60"])
    assert res.options["references"] == ["random", "pursuit", "evasion"]
    assert res.played == 2 * 2 * 2 * 2 and calls == [res.played]
    assert {json.loads(env).get("path") for _, env in stored(arena_run)} == {"batched"}


@pytest.mark.slow
def test_on_workers_the_same_rows_as_in_process(arena_run, tmp_path):
    other = tmp_path / "other"
    shutil.copytree(arena_run, other)
    here = tournament(arena_run)
    there = tournament(other, "executor=local", "max_parallel=2")
    assert there.played == here.played > 0

    def rows(run_dir: Path) -> list[str]:
        store = RunStore.reader(run_dir / "run.db")
        try:
            return sorted(json.dumps((m.key, m.env, m.results)) for m in store.matches())
        finally:
            store.close()

    assert rows(other) == rows(arena_run)


def test_batched_false_on_the_command_line_plays_per_copy(arena_run):
    first = tournament(arena_run, "batched=false")
    assert first.played > 0
    assert {json.loads(env).get("path") for _, env in stored(arena_run)} == {None}
    assert tournament(arena_run).played == first.played  # the batched path plays again
    assert tournament(arena_run, "batched=false").played == 0
