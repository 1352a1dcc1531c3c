from __future__ import annotations

from pathlib import Path

import pytest

from spwrap.config.schema import load_config
from spwrap.config.tree import load_file, parse_overrides, parse_value
from spwrap.errors import ConfigError
from spwrap_mpe.simple_tag import module_name

TAG = module_name()


@pytest.mark.parametrize(
    "text, value",
    [
        ("3", 3),
        ("3e-4", 3e-4),
        ("0.5", 0.5),
        ("true", True),
        ("False", False),
        ("null", None),
        ("adversary_*", "adversary_*"),
        ("[64, 64]", [64, 64]),
        ('{"a": 1}', {"a": 1}),
        ("uniform", "uniform"),
    ],
)
def test_parse_value(text, value):
    assert parse_value(text) == value


def test_parse_overrides_shorthands():
    tree = parse_overrides(
        [
            "env=pettingzoo",
            f"env.module={TAG}",
            "env.kwargs.num_obstacles=0",
            "teams.predator=adversary_*",
            "teams.predator.algo=sac",
            "teams.prey=agent_0,agent_1",
            "sampler=uniform",
            "algo.learning_rate=3e-4",
        ]
    )
    assert tree["env"] == {
        "name": "pettingzoo",
        "module": TAG,
        "kwargs": {"num_obstacles": 0},
    }
    assert tree["teams"]["predator"] == {"agents": ["adversary_*"], "algo": {"name": "sac"}}
    assert tree["teams"]["prey"] == {"agents": ["agent_0", "agent_1"]}
    assert tree["sampler"] == {"name": "uniform"}
    assert tree["algo"] == {"learning_rate": 3e-4}


@pytest.mark.parametrize("arg", ["rounds", "=3", "a..b=1"])
def test_malformed_override(arg):
    with pytest.raises(ConfigError, match="expected key=value"):
        parse_overrides([arg])


def test_defaults_and_plugin_params(registry):
    cfg = load_config(["env=toy", "env.n_prey=2", "algo.n_epochs=3"], registry=registry)
    d = cfg.as_dict()
    assert d["rounds"] == 50 and d["save_every"] == 1 and d["switch"] == "episode"
    assert d["sampler"]["name"] == "uniform" and d["algo"]["name"] == "ppo"
    assert d["algo"]["n_epochs"] == 3 and d["algo"]["gamma"] == 0.95
    assert d["env"] == {"name": "toy", **cfg.env.item.Params(n_prey=2).model_dump()}
    assert str(cfg.run_dir).startswith("runs/toy-uniform-")


@pytest.mark.parametrize(
    "args, fragments",
    [
        (["env=toy", "sampler=unifrom"], ["unknown sampler 'unifrom'", "did you mean 'uniform'"]),
        (["env=toy", "roudns=3"], ["unknown config key 'roudns'", "did you mean rounds"]),
        (["env=toy", "rounds=abc"], ["rounds", "'abc'", "expected int"]),
        (["env=toy", "rounds=0"], ["rounds", "greater than or equal to 1"]),
        (["env=toy", "env.n_pery=2"], ["'env.n_pery'", "did you mean env.n_prey"]),
        (["env=toy", "algo.learnig_rate=1"], ["'algo.learnig_rate'", "algo.learning_rate"]),
        (["env=toy", "sampler.delta=3"], ["'sampler.delta'"]),
        (["env=toy", "switch=sometimes"], ["switch", "'sometimes'"]),
        (["env=tyo"], ["unknown env pack 'tyo'", "'toy'"]),
        ([], ["no env given", "toy"]),
        (["env=toy", "teams.prey.algo=sca"], ["teams.prey.algo", "unknown backend 'sca'", "'sac'"]),
    ],
)
def test_errors_are_one_line_and_name_the_fix(registry, args, fragments):
    with pytest.raises(ConfigError) as exc:
        load_config(args, registry=registry)
    msg = str(exc.value)
    assert "\n" not in msg
    for f in fragments:
        assert f in msg


def test_team_algo_inherits_global_params_of_the_same_backend(registry):
    cfg = load_config(
        ["env=toy", "algo.n_epochs=2", "teams.prey.algo.gamma=0.5", "teams.predator.algo=sac"],
        registry=registry,
    )
    assert cfg.team_algos["prey"].params.n_epochs == 2
    assert cfg.team_algos["prey"].params.gamma == 0.5
    assert cfg.team_algos["predator"].name == "sac"
    assert cfg.team_algos["predator"].params.gamma == 0.99


@pytest.mark.parametrize(
    "name, text",
    [
        ("c.yaml", "env: toy\nrounds: 7\nsampler:\n  name: latest\nalgo:\n  n_epochs: 2\n"),
        ("c.toml", 'env = "toy"\nrounds = 7\n[sampler]\nname = "latest"\n[algo]\nn_epochs = 2\n'),
    ],
)
def test_config_file_then_overrides(registry, tmp_path: Path, name, text):
    path = tmp_path / name
    path.write_text(text)
    cfg = load_config(["rounds=9"], file=path, registry=registry)
    assert cfg.raw.rounds == 9
    assert cfg.sampler.name == "latest"
    assert cfg.algo.params.n_epochs == 2


def test_bad_config_files(tmp_path: Path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("rounds: [1,\n")
    with pytest.raises(ConfigError, match="is not valid"):
        load_file(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        load_file(tmp_path / "missing.yaml")
    lst = tmp_path / "list.yaml"
    lst.write_text("- 1\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_file(lst)
