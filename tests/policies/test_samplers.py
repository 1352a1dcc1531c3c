"""Samplers against their definitions (design.md "Samplers", thesis 3.2).

Distribution checks draw 10,000 picks with a fixed seed and require every version's
empirical frequency to be within 4.5 standard errors of its defined probability
(|f - p| <= 4.5 * sqrt(p (1 - p) / N)), a per-bin z-test that a correct sampler fails with
probability below 1e-4 over all bins of all tests.
"""

from __future__ import annotations

import pickle
import types

import numpy as np
import pytest
from pydantic import Field
from runkit import CrashAfter, rows

from spwrap import api, hookimpl
from spwrap.builtin.samplers import BUILTIN_SAMPLERS, gauss_weights
from spwrap.config.schema import load_config
from spwrap.errors import ConfigError, PluginError
from spwrap.plugins.registry import build_registry
from spwrap.plugins.sampler import Sampler, SamplerParams, SamplerSpec
from spwrap.policies.frozen import EnsembleOpponent, FrozenPolicy
from spwrap.testing import check_sampler, synthetic_versions

N = 10_000
#: The built-in samplers as the registry hands them out: bound to it, so the samplers over
#: a base sampler (ensemble, population) find their base.
BUILTINS = build_registry(autoload=False).samplers
BUILTIN_NAMES = [s.name for s in BUILTIN_SAMPLERS]


def frequencies(name, params, n_versions, context=None, picks=N, seed=0):
    sampler = BUILTINS.get(name).make(params)
    if context is not None:
        sampler.bind(context)
    versions = synthetic_versions(n_versions)
    sampler.prepare(0, versions)
    rng = np.random.default_rng(seed)
    counts = np.zeros(n_versions)
    for _ in range(picks):
        for v in sampler.pick(versions, rng):
            counts[v.idx] += 1
    return counts / counts.sum()


def assert_matches(freq, expected, n=N):
    expected = np.asarray(expected, dtype=np.float64)
    expected = expected / expected.sum()
    tol = 4.5 * np.sqrt(expected * (1 - expected) / n) + 1e-12
    assert np.all(np.abs(freq - expected) <= tol), (freq.round(4), expected.round(4))


class Stats:
    """A sampler context with fixed win statistics and a fixed online tournament."""

    learner_team, opponent_team, population = "predator", "prey", 0

    def __init__(self, stats=None, scores=None):
        self.stats = stats or {}
        self.scores = scores or {}
        self.evaluated: list[list[str]] = []

    def win_stats(self):
        return self.stats

    def evaluate(self, ids, episodes):
        self.evaluated.append(list(ids))
        return {i: self.scores[i] for i in ids}


def vid(i):
    return f"prey-p0-v{i:04d}"


@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_every_builtin_passes_the_kit(name):
    check_sampler(BUILTINS.get(name))


def test_a_sampler_over_a_base_needs_the_registry_it_came_from():
    unbound = next(s for s in BUILTIN_SAMPLERS if s.name == "ensemble")
    with pytest.raises(PluginError, match=r"registry.sampler\('ensemble'\)"):
        unbound.make({"base": "latest"})
    assert unbound.bound(BUILTINS.get).make({"base": "latest", "k": 2}).params.k == 2


def test_a_bound_spec_pickles_with_its_lookup():
    spec = pickle.loads(pickle.dumps(BUILTINS.get("population")))
    s = spec.make({"base": "delta_uniform", "delta": 2, "population_size": 3})
    assert type(s.base).__name__ == "DeltaUniform" and s.base.scale == 3
    with pytest.raises(PluginError, match="did you mean 'uniform'"):
        spec.make({"base": "unifrom"})


def test_latest_and_uniform():
    assert_matches(frequencies("latest", {}, 10), [0] * 9 + [1])
    assert_matches(frequencies("uniform", {}, 10), [1] * 10)


@pytest.mark.parametrize("delta, window", [(3, 3), (0.5, 5), (0.25, 3), (1.0, 10), (50, 10)])
def test_delta_uniform(delta, window):
    assert_matches(
        frequencies("delta_uniform", {"delta": delta}, 10), [0] * (10 - window) + [1] * window
    )


@pytest.mark.parametrize("bad", [0, -1, 1.5, 0.0])
def test_delta_rejects_bad_values(bad):
    with pytest.raises(ValueError, match="delta must be"):
        BUILTINS.get("delta_uniform").make({"delta": bad})


@pytest.mark.parametrize(
    "name, order", [("cyclic", [0, 1, 2, 3, 0, 1, 2]), ("reverse_cyclic", [3, 2, 1, 0, 3, 2, 1])]
)
def test_cyclic_orders_and_state(name, order):
    s = BUILTINS.get(name).make()
    versions = synthetic_versions(4)
    rng = np.random.default_rng(0)
    assert [s.pick(versions, rng)[0].idx for _ in range(7)] == order
    resumed = BUILTINS.get(name).make()
    resumed.load_state_dict(s.state_dict())
    assert resumed.pick(versions, rng)[0].idx == s.pick(versions, rng)[0].idx
    assert_matches(frequencies(name, {}, 10), [1] * 10)


@pytest.mark.parametrize("mean, sigma", [(1.0, 0.2), (0.5, 0.1), (0.0, 0.3)])
def test_gauss(mean, sigma):
    idx = np.arange(10)
    expected = np.exp(-0.5 * ((idx - mean * 9) / (sigma * 10)) ** 2)
    assert_matches(frequencies("gauss", {"mean": mean, "sigma": sigma}, 10), expected)


def test_gauss_sigma_near_zero_is_a_point_mass():
    np.testing.assert_array_equal(gauss_weights(5, 1.0, 0.0), [0, 0, 0, 0, 1])
    assert_matches(frequencies("gauss", {"sigma": 1e-12}, 10), [0] * 9 + [1])
    assert_matches(frequencies("gauss", {"mean": 0.5, "sigma": 0.0}, 5), [0, 0, 1, 0, 0])


@pytest.mark.parametrize(
    "weighting, weight",
    [("hard", lambda x: (1 - x) ** 2), ("var", lambda x: x * (1 - x)), ("linear", lambda x: 1 - x)],
)
def test_pfsp_weights_by_win_rate(weighting, weight):
    # learner win rates with prior (w + 0.5) / (g + 1): v0 unplayed -> 0.5
    stats = {vid(1): (9, 9), vid(2): (0, 9), vid(3): (4, 9)}
    x = np.array([0.5, 9.5 / 10, 0.5 / 10, 4.5 / 10])
    assert_matches(frequencies("pfsp", {"weighting": weighting}, 4, Stats(stats)), weight(x))


@pytest.mark.parametrize("wins", [0, 1])
@pytest.mark.parametrize("weighting", ["hard", "var", "linear"])
def test_pfsp_all_win_rates_zero_or_one(weighting, wins):
    stats = {vid(i): (wins * 10_000, 10_000) for i in range(5)}
    params = {"weighting": weighting, "prior_wins": 0.0, "prior_games": 1e-9}
    freq = frequencies("pfsp", params, 5, Stats(stats))
    assert np.isclose(freq.sum(), 1.0)
    assert_matches(freq, [1] * 5)  # every weight equal (or all zero): uniform


def test_competitive_prefers_versions_hard_to_beat():
    scores = {vid(0): 1.0, vid(1): 0.5, vid(2): 0.0}
    ctx = Stats(scores=scores)
    freq = frequencies("competitive", {"floor": 0.1}, 3, ctx)
    assert_matches(freq, [0.1, 0.6, 1.1])
    assert ctx.evaluated == [[vid(0), vid(1), vid(2)]]


def test_competitive_reevaluates_every_eval_every_rounds():
    ctx = Stats(scores={vid(i): 0.5 for i in range(4)})
    s = BUILTINS.get("competitive").make({"eval_every": 2})
    s.bind(ctx)
    s.prepare(0, synthetic_versions(3))
    s.prepare(1, synthetic_versions(4))  # not due: only the new version is played
    s.prepare(2, synthetic_versions(4))  # due: everything again
    assert ctx.evaluated == [[vid(0), vid(1), vid(2)], [vid(3)], [vid(i) for i in range(4)]]


def test_one_version_archive_always_picks_it():
    for name in BUILTIN_NAMES:
        ctx = Stats(scores={vid(0): 0.3})
        assert_matches(frequencies(name, {}, 1, ctx, picks=200), [1], n=200)


def test_latest_ratio_mixes_in_the_newest():
    freq = frequencies("uniform", {"latest_ratio": 0.3}, 10)
    assert_matches(freq, [0.07] * 9 + [0.37])


def test_population_delta_window_scales_with_population_size():
    freq = frequencies(
        "population", {"base": "delta_uniform", "delta": 2, "population_size": 3}, 10
    )
    assert_matches(freq, [0] * 4 + [1] * 6)


def test_ensemble_picks_k_versions_and_averages_members():
    s = BUILTINS.get("ensemble").make({"k": 3, "base": "latest"})
    assert [v.idx for v in s.pick(synthetic_versions(5), np.random.default_rng(0))] == [4, 4, 4]
    rng = np.random.default_rng(0)

    def member(dist, out):
        arch = {
            "format": "spwrap.mlp/1",
            "dist": dist,
            "n_hidden": 1,
            "activation": "tanh",
            "obs_shape": [3],
        }
        t = {
            "hidden.0.weight": rng.normal(size=(4, 3)),
            "hidden.0.bias": rng.normal(size=4),
            "head.weight": rng.normal(size=(out, 4)),
            "head.bias": rng.normal(size=out),
        }
        if dist == "gaussian":
            arch |= {"action_shape": [out], "low": [-9.0] * out, "high": [9.0] * out}
            t["log_std"] = np.zeros(out)
        else:
            arch["n_actions"] = out
        return FrozenPolicy(t, arch)

    obs = rng.random((50, 3), dtype=np.float32)
    boxes = [member("gaussian", 2) for _ in range(3)]
    np.testing.assert_allclose(
        EnsembleOpponent(boxes).act(obs, deterministic=True),
        np.mean([m.act(obs, True) for m in boxes], axis=0),
        atol=1e-6,
    )
    cats = [member("categorical", 4) for _ in range(3)]
    ens = EnsembleOpponent(cats, seed=0)
    mean_probs = np.mean([m.action_probs(obs) for m in cats], axis=0)
    np.testing.assert_allclose(ens.action_probs(obs), mean_probs, atol=1e-7)
    np.testing.assert_array_equal(ens.act(obs, deterministic=True), mean_probs.argmax(axis=1))
    one = obs[:1].repeat(20_000, axis=0)
    counts = np.bincount(ens.act(one), minlength=4) / 20_000
    assert np.all(np.abs(counts - mean_probs[0]) < 0.015)


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["sampler=population", "sampler.base=nope"], "sampler.base: unknown sampler 'nope'"),
        (
            ["sampler=population", "sampler.base=delta_uniform", "sampler.detla=2"],
            "did you mean sampler.delta",
        ),
        (["sampler=delta_uniform", "sampler.delta=1.5"], "sampler.delta"),
        (["sampler=pfsp", "sampler.weighting=soft"], "sampler.weighting"),
    ],
)
def test_sampler_config_errors(registry, args, fragment):
    with pytest.raises(ConfigError) as exc:
        load_config(["env=toy", *args], registry=registry)
    assert fragment in str(exc.value)


TINY = ["env=toy", "steps_per_round=64", "algo.n_epochs=1", "seed=1"]


def test_population_run_shares_one_archive(tmp_path):
    run_dir = tmp_path / "pop"
    api.run([*TINY, "rounds=2", "sampler=population", "population_size=3", f"run_dir={run_dir}"])
    pops = rows(
        run_dir,
        "SELECT team, population, count(*) FROM versions "
        "GROUP BY team, population ORDER BY team, population",
    )
    assert pops == [("predator", p, 3) for p in range(3)] + [("prey", p, 3) for p in range(3)]
    learners = rows(run_dir, "SELECT DISTINCT team, population FROM picks")
    assert len(learners) == 6
    opp_pops = {r[0].split("-")[1] for r in rows(run_dir, "SELECT opponent_version FROM picks")}
    assert opp_pops == {"p0", "p1", "p2"}  # opponents drawn across every population


def test_population_sampler_defaults_to_five_learners(tmp_path):
    api.run([*TINY, "rounds=1", "sampler=population", f"run_dir={tmp_path}/p"])
    assert rows(tmp_path / "p", "SELECT count(DISTINCT population) FROM versions") == [(5,)]


def test_scripted_bots_mix_into_the_pool(tmp_path):
    api.run(
        [
            *TINY,
            "rounds=2",
            "sampler.scripted=still",
            "sampler.scripted_ratio=0.5",
            f"run_dir={tmp_path}/s",
        ]
    )
    labels = [r[0] for r in rows(tmp_path / "s", "SELECT opponent_version FROM picks")]
    assert "scripted:still" in labels and any(not x.startswith("scripted:") for x in labels)
    with pytest.raises(ConfigError, match="has no bot 'pursuit'; it has: still"):
        api.run(
            [
                *TINY,
                "sampler.scripted=pursuit",
                "sampler.scripted_ratio=0.5",
                f"run_dir={tmp_path}/t",
            ]
        )


SAC = [
    "algo=sac",
    "env.continuous=true",
    "algo.learning_starts=16",
    "algo.buffer_size=5000",
    "algo.batch_size=32",
]


@pytest.mark.parametrize(
    "sampler, extra",
    [
        pytest.param("cyclic", [], marks=pytest.mark.slow),
        ("pfsp", []),
        pytest.param("uniform", [], marks=pytest.mark.slow),
        pytest.param("uniform", SAC, marks=pytest.mark.slow),
    ],
    ids=["cyclic", "pfsp", "uniform", "uniform-sac"],
)
def test_resumed_run_makes_the_same_picks(tmp_path, sampler, extra):
    base = [a for a in TINY if not a.startswith("algo.n_epochs")] if extra else TINY
    args = [*base, "rounds=3", f"sampler={sampler}", "sampler.latest_ratio=0.2", *extra]
    api.run([*args, f"run_dir={tmp_path}/a"])
    with pytest.raises(KeyboardInterrupt):
        api.run([*args, f"run_dir={tmp_path}/b"], reporter=CrashAfter(3, KeyboardInterrupt))
    api.resume(tmp_path / "b")
    q = (
        "SELECT round, team, population, learner_version, opponent_team, opponent_version "
        "FROM picks ORDER BY id"
    )
    assert rows(tmp_path / "a", q) == rows(tmp_path / "b", q)
    q = "SELECT round, team, opponent_version, winner, length FROM episodes ORDER BY id"
    assert rows(tmp_path / "a", q) == rows(tmp_path / "b", q)
    q = "SELECT id, sha256 FROM versions ORDER BY id"
    assert rows(tmp_path / "a", q) == rows(tmp_path / "b", q)
    # the online Elo (state saved with each phase) goes on exactly too
    import csv

    def elo(d):
        with open(d / "metrics.csv") as f:
            return [(r["round"], r["team"], r["elo"]) for r in csv.DictReader(f)]

    assert elo(tmp_path / "a") == elo(tmp_path / "b")
    assert len({e for _, _, e in elo(tmp_path / "a")}) > 1


class OldestParams(SamplerParams):
    skip: int = Field(0, ge=0, description="versions skipped from the oldest")


class Oldest(Sampler):
    """A plugin's sampler: the oldest version (after ``skip``)."""

    Params = OldestParams

    def choose(self, versions, rng):
        return [versions[min(self.params.skip, len(versions) - 1)]]


OLDEST_PLUGIN = types.SimpleNamespace(
    spwrap_register_samplers=hookimpl(lambda: [SamplerSpec("oldest", Oldest, OldestParams)])
)


@pytest.mark.parametrize(
    "args",
    [
        ["sampler=ensemble", "sampler.k=2"],
        ["sampler=population", "population_size=2"],
    ],
    ids=["ensemble", "population"],
)
def test_a_plugins_sampler_is_the_base_of_ensemble_and_population(tmp_path, args):
    """Validated and built against the registry passed in, not the process-wide one (the
    sampler is registered only in a private registry)."""
    reg = build_registry([OLDEST_PLUGIN], autoload=False)
    base = [*TINY, "rounds=3", *args, "sampler.base=oldest"]
    with pytest.raises(ConfigError, match="did you mean sampler.skip"):
        load_config([*base, "sampler.skp=1"], registry=reg)
    run_dir = tmp_path / "run"
    api.run([*base, "sampler.skip=0", f"run_dir={run_dir}"], registry=reg)
    first = dict(
        rows(
            run_dir,
            "SELECT team, id FROM versions WHERE id IN "
            "(SELECT min(id) FROM versions GROUP BY team)",
        )
    )
    picks = rows(run_dir, "SELECT opponent_team, opponent_version FROM picks")
    assert len(picks) > 4
    for team, label in picks:  # an ensemble's label joins its members with '&'
        assert set(label.split("&")) == {first[team]}
