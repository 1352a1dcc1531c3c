from __future__ import annotations

import json
import sqlite3

import numpy as np
import pytest
from typer.testing import CliRunner

from spwrap import api
from spwrap.cli.root import app
from spwrap.errors import ConfigError, RunStateError
from spwrap.evaluation.crosstest import gains, group_summary, run_scores
from spwrap.evaluation.engine import EvalRun, MatchRunner, MatchSpec
from spwrap.evaluation.tournament import ideal_matrix, progress_score, select_indices

TINY = ["env=toy", "rounds=3", "steps_per_round=64", "algo.n_epochs=1"]
runner = CliRunner()


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Three tiny real runs: two seeds of uniform, one of latest."""
    base = tmp_path_factory.mktemp("evalruns")
    dirs = []
    for name, sampler, seed in (("u0", "uniform", 0), ("u1", "uniform", 1), ("l0", "latest", 0)):
        d = base / name
        api.run([*TINY, f"sampler={sampler}", f"seed={seed}", "env.randomize=true", f"run_dir={d}"])
        dirs.append(d)
    return dirs


def n_matches(run_dir):
    conn = sqlite3.connect(run_dir / "run.db")
    try:
        return conn.execute("SELECT count(*), coalesce(sum(episodes), 0) FROM matches").fetchone()
    finally:
        conn.close()


# --- pure functions, hand-computed ----------------------------------------------------------
def test_select_indices_every_kth_plus_last():
    assert select_indices(8, 3) == [0, 3, 6, 7]
    assert select_indices(7, 3) == [0, 3, 6]
    assert select_indices(4, 1) == [0, 1, 2, 3]
    assert select_indices(1, 3) == [0]
    assert select_indices(0, 3) == []


def test_progress_score_of_ideal_reversed_and_flat_matrices():
    n = 4
    i, j = np.arange(n)[:, None], np.arange(n)[None, :]
    # predators (A) train first in a round: A_i is later than B_j iff i > j; (0, 0) untrained
    later = np.where(i > j, 1.0, 0.0)
    later[0, 0] = np.nan
    ideal = ideal_matrix(n, n)
    assert progress_score(ideal, later) == 1.0
    assert progress_score(1.0 - ideal, later) == 0.0
    assert progress_score(np.full((n, n), 0.5), later) == 0.5  # ties count half
    # the predator always wins: it is later in 6 of the 15 compared cells
    assert progress_score(np.ones((n, n)), later) == pytest.approx(6 / 15)
    # by hand, 2 x 2: cells (1,0) A later and wins, (0,1) B later and loses, (1,1) B later wins
    perf = np.array([[0.9, 0.7], [0.8, 0.2]])
    later2 = np.array([[np.nan, 0.0], [1.0, 0.0]])
    assert progress_score(perf, later2) == pytest.approx(2 / 3)
    assert np.isnan(progress_score(perf, np.full((2, 2), np.nan)))


def test_crosstest_gains_by_hand():
    # P(pred_i vs prey_j) and P(prey_i vs pred_j) for two runs
    perf = {"pred": np.array([[0.5, 0.9], [0.2, 0.4]]), "prey": np.array([[0.5, 0.6], [0.3, 0.6]])}
    per_team, total = gains(perf)
    # predator gain(0, 1) = P(pred0 vs prey1) - P(pred0 vs prey0) = 0.9 - 0.5
    assert per_team["pred"][0, 1] == pytest.approx(0.4)
    assert per_team["pred"][1, 0] == pytest.approx(0.2 - 0.4)
    assert per_team["prey"][0, 1] == pytest.approx(0.1)
    assert per_team["prey"][1, 0] == pytest.approx(0.3 - 0.6)
    np.testing.assert_allclose(total, [[0.0, 0.5], [-0.5, 0.0]])
    np.testing.assert_allclose(run_scores(total), [0.5, -0.5])
    g = group_summary(
        ["a", "b", "c"], ["s", "s", "t"], np.array([[0, 1.0, 0.2], [-1, 0, 0.4], [-0.2, -0.4, 0]])
    )
    assert g["s"]["n"] == 2 and g["s"]["mean"] == pytest.approx((0.6 - 0.3) / 2)
    assert g["s"]["std"] == pytest.approx(0.45)
    assert g["s"]["vs"]["t"]["mean"] == pytest.approx(0.3)


# --- the batched runner --------------------------------------------------------------------
class Counting:
    """Wraps a policy and records the batch size of every act() call."""

    def __init__(self, inner):
        self.inner, self.calls = inner, []

    def act(self, obs, deterministic=False):
        self.calls.append(len(obs))
        return self.inner.act(obs, deterministic)


def test_runner_makes_one_act_call_per_version_per_step(runs):
    with EvalRun(runs[0]) as run:
        wrapped = {}
        plain = run.policy
        run.policy = lambda p: wrapped.setdefault(p.version, Counting(plain(p)))
        pred, prey = run.latest("predator"), run.latest("prey")
        prey0 = run.resolve_version("prey", 0)
        specs = [MatchSpec((pred, prey), 4, seed=100), MatchSpec((pred, prey0), 4, seed=100)]
        r = MatchRunner(run.env, n_envs=8)
        res = r.play(specs, [run])
        assert [x.played for x in res] == [4, 4]
        calls = wrapped[pred.version].calls
        # the predator plays in all 8 copies but is called once per step, never per copy
        assert max(calls) == 8 and len(calls) == max(o.length for x in res for o in x.outcomes)
        assert sum(calls) == r.env_steps == sum(o.length for x in res for o in x.outcomes)
        # seeds are per episode: the same match again gives the same outcomes, from the cache
        again = MatchRunner(run.env).play([MatchSpec((pred, prey), 6, seed=100)], [run])[0]
        assert again.played == 2 and again.outcomes[:4] == res[0].outcomes


# --- tournament ----------------------------------------------------------------------------
def test_tournament_stores_matrix_and_second_run_plays_nothing(runs):
    run_dir = runs[0]
    rows0, eps0 = n_matches(run_dir)
    first = api.tournament(run_dir, ["every=2", "episodes=2"])
    (m,) = first.matrices
    assert m.teams == ("predator", "prey")
    assert [p.idx for p in m.a] == [0, 2, 3] and [p.idx for p in m.b] == [0, 2, 3]
    assert first.played == 3 * 3 * 2 and first.cached == 0
    assert m.perf.shape == (3, 3) and np.all((m.perf >= 0) & (m.perf <= 1))
    np.testing.assert_allclose(m.win_a + m.win_b + m.draw, 1.0)
    assert np.all(m.length >= 1) and np.all(m.length <= 20)
    saved = json.loads((run_dir / "evaluation" / "tournament.json").read_text())
    assert saved["matrices"][0]["perf"] == m.perf.tolist()
    assert all(p.exists() and p.stat().st_size > 1000 for p in first.figures)
    assert n_matches(run_dir) == (rows0 + 9, eps0 + 18)

    res = runner.invoke(app, ["tournament", "-q", str(run_dir), "every=2", "episodes=2"])
    assert res.exit_code == 0, res.output
    assert "0 episodes played, 18 from the cache" in res.stdout
    assert "progress score predator vs prey" in res.stdout
    assert n_matches(run_dir) == (rows0 + 9, eps0 + 18)  # nothing new stored
    # more episodes a cell: only the missing ones are played
    more = api.tournament(run_dir, ["every=2", "episodes=3"])
    assert more.played == 9 and more.cached == 18
    length = api.tournament(run_dir, ["every=2", "episodes=3", "metric=length"])
    assert length.played == 0
    np.testing.assert_allclose(length.matrices[0].perf, 1 - length.matrices[0].length / 20)


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["every=0"], "every"),
        (["evry=2"], "did you mean every"),
        (["metric=elo"], "'win' or 'length'"),
        (["episodes"], "expected key=value"),
        (["metric=length", "long_team=wolf"], "long_team"),
    ],
)
def test_tournament_bad_options_are_one_line_errors(runs, args, fragment):
    with pytest.raises(ConfigError, match=fragment):
        api.tournament(runs[0], args)
    res = runner.invoke(app, ["tournament", "-q", str(runs[0]), *args])
    assert res.exit_code == 1 and fragment in res.output and "Traceback" not in res.output


def test_tournament_of_a_non_run_fails_cleanly(tmp_path):
    with pytest.raises(RunStateError, match="not a spwrap run"):
        api.tournament(tmp_path)


# --- crosstest -----------------------------------------------------------------------------
def test_crosstest_of_three_runs(runs):
    res = api.crosstest(runs, ["episodes=2", "search_radius=2"])
    n = len(runs)
    assert res.total.shape == (n, n) and res.samplers == ["uniform", "uniform", "latest"]
    np.testing.assert_allclose(np.diag(res.total), 0.0)
    # win-rate P is constant-sum per match, so total(i, j) = P_pred(i, j) - P_pred(j, i)
    np.testing.assert_allclose(res.total, -res.total.T, atol=1e-12)
    np.testing.assert_allclose(res.total, res.perf["predator"] - res.perf["predator"].T)
    for b in res.best:  # best versions come from the last 2 rounds
        assert all(p.round >= 1 for p in b.values())
    assert [lab for lab, _ in res.ranking] == [
        res.labels[i] for i in np.argsort(-res.scores, kind="stable")
    ]
    assert res.has_seeds and res.groups["uniform"]["n"] == 2
    assert (
        json.loads((runs[0] / "evaluation" / "crosstest.json").read_text())["labels"] == res.labels
    )
    out = runner.invoke(app, ["crosstest", "-q", *map(str, runs), "episodes=2", "search_radius=2"])
    assert out.exit_code == 0, out.output
    assert "0 episodes played" in out.stdout and "samplers over seeds" in out.stdout


def test_crosstest_needs_two_distinct_runs_on_one_env(runs, tmp_path):
    with pytest.raises(ConfigError, match="at least two runs"):
        api.crosstest(runs[:1])
    with pytest.raises(ConfigError, match="given twice"):
        api.crosstest([runs[0], runs[0]])
    other = tmp_path / "other"
    api.run(
        [
            *TINY[:1],
            "rounds=1",
            "steps_per_round=64",
            "algo.n_epochs=1",
            "env.max_cycles=10",
            f"run_dir={other}",
        ]
    )
    with pytest.raises(ConfigError, match="different envs"):
        api.crosstest([runs[0], other])


def test_an_interrupted_tournament_keeps_what_it_played_and_goes_on_from_there(
    tmp_path_factory, monkeypatch
):
    """The cache is written every SAVE_EVERY episodes: Ctrl-C in the middle keeps the
    episodes up to the last write, and the same command plays only the rest, to the same
    matrix as a tournament never interrupted."""
    import spwrap.evaluation.engine.runner as runner_mod

    base = tmp_path_factory.mktemp("interrupted")
    whole, cut = base / "whole", base / "cut"
    for d in (whole, cut):
        api.run([*TINY, "seed=4", "env.randomize=true", f"run_dir={d}"])
    opts = ["episodes=2", "every=1"]
    expected = api.tournament(whole, opts)
    monkeypatch.setattr(runner_mod, "SAVE_EVERY", 6)
    asked = expected.played

    def stop(done, total):
        if done >= 13:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        api.tournament(cut, opts, progress=stop)
    kept = n_matches(cut)[1]
    assert 12 <= kept < asked  # two whole writes of 6 episodes, not the third
    again = api.tournament(cut, opts)
    assert again.played == asked - kept and again.cached == kept
    for a, b in zip(again.matrices, expected.matrices, strict=True):
        np.testing.assert_array_equal(a.perf, b.perf)
        np.testing.assert_array_equal(a.length, b.length)


def test_a_stochastic_tournament_plays_the_same_episodes_in_any_batch(tmp_path_factory):
    """deterministic=false: each episode samples from its own generator (its match's seed
    and index, the player's team), so the matrix is the same with 64 copies stepped
    together or 3, and again from an empty cache."""
    base = tmp_path_factory.mktemp("stochastic")
    runs = []
    for name in ("wide", "narrow"):
        api.run([*TINY, "seed=4", "env.randomize=true", f"run_dir={base / name}"])
        runs.append(base / name)
    opts = ["episodes=2", "every=1", "deterministic=false"]
    wide = api.tournament(runs[0], [*opts, "n_envs=64"])
    narrow = api.tournament(runs[1], [*opts, "n_envs=3"])
    assert wide.played == narrow.played > 0
    for a, b in zip(wide.matrices, narrow.matrices, strict=True):
        np.testing.assert_array_equal(a.perf, b.perf)
        np.testing.assert_array_equal(a.length, b.length)
    greedy = api.tournament(runs[0], ["episodes=2", "every=1"])
    assert any(  # sampling matters here: the test could see a batch-dependent noise
        not np.array_equal(a.length, g.length)
        for a, g in zip(wide.matrices, greedy.matrices, strict=True)
    )
