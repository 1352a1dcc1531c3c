"""``spwrap.api`` takes the config as keyword arguments and mappings, as well as ``key=value``
strings: the same keys, the same checks, the same runs."""

from __future__ import annotations

import json

import pytest

from spwrap import api
from spwrap.config.tree import as_overrides
from spwrap.errors import ConfigError
from spwrap.sweep.plan import as_sweep_args, parse_args

TINY = {"env": "toy", "rounds": 1, "steps_per_round": 64}


def test_keywords_a_mapping_and_strings_make_the_same_config(tmp_path):
    run = tmp_path / "kw"
    api.run(**TINY, run_dir=str(run), algo={"name": "ppo", "learning_rate": 1e-3, "n_epochs": 1})
    by_kw = api.load_run_config(run)
    assert by_kw.algo.params.learning_rate == 1e-3 and by_kw.algo.params.n_epochs == 1
    strings = ["env=toy", "rounds=1", "steps_per_round=64", f"run_dir={run}"]
    strings += ["algo=ppo", "algo.learning_rate=1e-3", "algo.n_epochs=1"]
    from spwrap.config.schema import load_config

    assert load_config(strings).as_dict() == by_kw.as_dict()
    mapping = {**TINY, "run_dir": str(run), "algo.name": "ppo", "algo": {"n_epochs": 1}}
    assert load_config(as_overrides(mapping, {"algo.learning_rate": 1e-3})).as_dict() == (
        by_kw.as_dict()
    )


def test_values_keep_their_types_through_key_value_strings():
    args = as_overrides(
        {"teams": {"prey": ["agent_0", "agent_1"]}, "env": {"kwargs": {"a": {"b": 1}}}},
        {"deterministic_opponents": True, "eval_every": None, "run_dir": "a=b"},
    )
    assert args == [
        'teams.prey=["agent_0", "agent_1"]',
        f"env.kwargs={json.dumps({'a': {'b': 1}})}",
        "deterministic_opponents=true",
        "eval_every=null",
        "run_dir=a=b",
    ]
    with pytest.raises(ConfigError, match="config keys are strings"):
        as_overrides({1: 2})


def test_a_sweeps_keywords_are_its_command_line():
    args = as_sweep_args(
        {"env": "toy", "grid": {"seed": [0, 1]}},
        {"rounds": 2, "algo": {"net_arch": [64, 64]}, "grid": {"sampler": ["uniform", "pfsp"]}},
    )
    line = parse_args(args)
    assert line.tree == {"env": {"name": "toy"}, "rounds": 2, "algo": {"net_arch": [64, 64]}}
    assert line.axes == {"seed": [0, 1], "sampler": ["uniform", "pfsp"]}
    with pytest.raises(ConfigError, match="must be a non-empty list"):
        as_sweep_args([], {"grid": {"seed": 3}})


@pytest.mark.slow  # a sweep of two runs, on workers
def test_a_sweep_takes_keywords_and_a_grid(tmp_path):
    res = api.sweep(
        **TINY, grid={"seed": [0, 1]}, sweep_dir=str(tmp_path / "s"), algo={"n_epochs": 1}
    )
    assert [(r.name, r.status) for r in res.rows] == [("seed-0", "done"), ("seed-1", "done")]
    db = tmp_path / "s" / "seed-0" / "run.db"
    stamp = db.stat().st_mtime_ns
    args = ["env=toy", "rounds=1", "steps_per_round=64", "seed=0,1", "algo.n_epochs=1"]
    again = api.sweep([*args, f"sweep_dir={tmp_path / 's'}"])  # the same plan: nothing to do
    assert [r.name for r in again.rows] == ["seed-0", "seed-1"]
    assert db.stat().st_mtime_ns == stamp


def test_evaluation_options_as_keywords(tmp_path):
    run = tmp_path / "run"
    api.run(**TINY, run_dir=str(run), algo={"n_epochs": 1})
    res = api.tournament(run, every=1, episodes=1)
    assert res.matrices
    with pytest.raises(ConfigError, match="unknown option 'evry'"):
        api.tournament(run, evry=1)
    pytest.importorskip("onnx", reason="the onnx extra")
    [model] = api.export(run, team="prey")
    assert model.team == "prey" and model.path.is_file()
