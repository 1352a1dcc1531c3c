"""sb3-contrib's TQC and TRPO through spwrap: the backend check, the registry, per-team
training on toy (fast) and on arena (slow), resume bit for bit."""

from __future__ import annotations

import json
import subprocess
import sys
from typing import Any

import pytest
import yaml

from spwrap import api
from spwrap.errors import ConfigError
from spwrap.plugins.registry import build_registry
from spwrap.testing import check_backend, version_hashes
from spwrap_sb3_contrib.plugin import TQC, TRPO

TINY_TQC = {"learning_starts": 8, "buffer_size": 500, "batch_size": 16, "net_arch": [16]}
TINY_TRPO = {"n_critic_updates": 2, "batch_size": 32, "net_arch": [16]}


def test_tqc_passes_check_backend():
    check_backend(TQC, TINY_TQC | {"n_quantiles": 5})


def test_trpo_passes_check_backend():
    check_backend(TRPO, TINY_TRPO)


def test_plugins_json_lists_tqc_and_trpo_with_their_package():
    out = subprocess.run(
        [sys.executable, "-m", "spwrap.cli", "plugins", "--json"],
        capture_output=True,
        text=True,
        check=True,
    )
    rows = {r["name"]: r for r in json.loads(out.stdout)["backends"]}
    for name in ("tqc", "trpo"):
        assert rows[name]["package"] == "spwrap-sb3-contrib"
        assert rows[name]["version"] == "0.1.0"
    assert rows["ppo"]["package"] == "spwrap"


def test_tqc_refuses_discrete_actions_in_one_line(tmp_path):
    with pytest.raises(ConfigError, match=r"algo 'tqc' needs a continuous \(Box\) action space"):
        api.run(["env=toy", "algo=tqc", "rounds=1", f"run_dir={tmp_path}/r"])
    assert not (tmp_path / "r").exists()


def _args(teams: dict[str, tuple[str, dict[str, Any]]]) -> list[str]:
    out = []
    for team, (algo, params) in teams.items():
        out.append(f"teams.{team}.algo={algo}")
        out += [f"teams.{team}.algo.{k}={json.dumps(v)}" for k, v in params.items()]
    return out


def test_toy_trains_each_team_with_its_own_contrib_backend_and_resumes_bit_for_bit(tmp_path):
    """The fast smoke: on continuous toy the predator learns with TRPO, the prey with TQC."""
    base = [
        "env=toy",
        "env.continuous=true",
        "steps_per_round=64",
        "seed=1",
        *_args({"predator": ("trpo", TINY_TRPO), "prey": ("tqc", TINY_TQC)}),
    ]
    whole = tmp_path / "whole"
    summary = api.run([*base, "rounds=2", f"run_dir={whole}"])
    assert summary["teams"]["predator"]["versions"] == summary["teams"]["prey"]["versions"] == 3
    config = yaml.safe_load((whole / "config.yaml").read_text())
    assert config["teams"]["predator"]["algo"]["name"] == "trpo"
    assert config["teams"]["prey"]["algo"]["name"] == "tqc"
    assert config["teams"]["prey"]["algo"]["n_quantiles"] == 25  # defaults recorded
    files = sorted(p.name for p in (whole / "learners").iterdir())
    assert any(f.endswith(".buffer.safetensors") and f.startswith("prey") for f in files)
    assert not any(f.endswith(".buffer.safetensors") and f.startswith("predator") for f in files)

    part = tmp_path / "part"
    api.run([*base, "rounds=1", f"run_dir={part}"])
    api.resume(part, ["rounds=2"])
    assert version_hashes(part) == version_hashes(whole)


@pytest.mark.slow
@pytest.mark.parametrize(
    "teams",
    [
        {"predator": ("tqc", TINY_TQC), "prey": ("tqc", TINY_TQC)},
        {"predator": ("trpo", TINY_TRPO), "prey": ("trpo", TINY_TRPO)},
        {"predator": ("trpo", TINY_TRPO), "prey": ("tqc", TINY_TQC)},
    ],
    ids=["tqc", "trpo", "trpo-vs-tqc"],
)
def test_arena_trains_end_to_end_with_tqc_and_trpo(tmp_path, teams):
    registry = build_registry()
    run_dir = tmp_path / "arena"
    summary = api.run(
        [
            "env=arena",
            "env.max_cycles=40",
            "n_envs=4",
            "rounds=2",
            "steps_per_round=256",
            "seed=0",
            *_args(teams),
            f"run_dir={run_dir}",
        ],
        registry=registry,
    )
    assert summary["episodes"] > 0
    for team in teams:
        assert summary["teams"][team]["versions"] == 3
    # every version is an exported FrozenPolicy the evaluation engine plays
    result = api.tournament(run_dir, ["every=1", "episodes=1"], registry=registry)
    (matrix,) = result.matrices
    assert matrix.perf.shape == (3, 3) and result.played == 9
