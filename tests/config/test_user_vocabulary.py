"""Errors in the words of SB3 and PettingZoo users: SB3's names lead to spwrap's keys, an
unknown key gets the nearest valid ones, plugin names match whatever their case."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from spwrap import api
from spwrap.cli.root import app
from spwrap.errors import ConfigError


def run_error(*args: str) -> str:
    result = CliRunner().invoke(app, ["run", *args])
    assert result.exit_code == 1, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.output
    return lines[0]


@pytest.mark.parametrize(
    ("arg", "expected"),
    [
        ("total_timesteps=10000", "did you mean steps_per_round?"),
        ("algo.total_timesteps=10000", "did you mean steps_per_round?"),
        ("learning_rate=3e-4", "did you mean algo.learning_rate?"),
        ("n_epochs=5", "did you mean algo.n_epochs?"),
        ("buffer_size=1000", "did you mean algo.buffer_size?"),
        ("gae_lambda=0.9", "did you mean algo.gae_lambda?"),
        ("lerning_rate=3e-4", "did you mean algo.learning_rate?"),
        ("policy_kwargs={}", "did you mean algo.net_arch?"),
        ("env_kwargs={}", "did you mean env.KEY?"),
        ("target_kl=0.01", "an SB3 argument spwrap's backends do not take"),
    ],
)
def test_sb3_names_lead_to_spwrap_keys(arg, expected):
    assert expected in run_error("env=toy", arg)


def test_an_unknown_key_gets_the_nearest_keys_not_an_alphabetical_list():
    line = run_error("env=toy", "steps_per_rond=64")
    assert "did you mean steps_per_round?" in line
    near = line.split("nearest valid keys here: ")[1].split(", ")
    assert near[0] == "steps_per_round" and len(near) == 5
    line = run_error("env=toy", "algo.lr=1")
    assert "algo.learning_rate" in line.split("nearest valid keys here: ")[1]


def test_plugin_names_match_whatever_their_case(tmp_path):
    summary = api.run(
        env="TOY",
        algo="PPO",
        sampler="Uniform",
        rounds=1,
        steps_per_round=64,
        run_dir=str(tmp_path / "run"),
    )
    cfg = api.load_run_config(tmp_path / "run")
    assert (cfg.env.name, cfg.algo.name, cfg.sampler.name) == ("toy", "ppo", "uniform")
    assert summary["versions"] >= 2
    assert "did you mean 'ppo'?" in run_error("env=toy", "algo=PQO")


def test_a_module_path_as_env_suggests_the_pettingzoo_pack():
    line = run_error("env=mpe2.simple_tag_v3")
    assert "'mpe_tag'" in line
    assert "env=pettingzoo env.module=mpe2.simple_tag_v3" in line


def test_keyword_arguments_and_mappings_are_checked_as_key_value_strings():
    with pytest.raises(ConfigError) as kw:
        api.run(env="toy", total_timesteps=100)
    with pytest.raises(ConfigError) as strings:
        api.run(["env=toy", "total_timesteps=100"])
    assert str(kw.value) == str(strings.value)
    with pytest.raises(ConfigError, match="unknown config key 'algo.lerning_rate'"):
        api.run({"env": "toy", "algo": {"name": "ppo", "lerning_rate": 1e-3}})
    with pytest.raises(ConfigError, match="bad value for rounds"):
        api.run(env="toy", rounds=0)
    with pytest.raises(ConfigError, match="list of key=value strings"):
        api.run("env=toy")  # type: ignore[arg-type]
