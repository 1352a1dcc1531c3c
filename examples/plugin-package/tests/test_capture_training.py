"""spwrap finds the installed package through its entry point and trains on it end to end.

These tests need the package installed (``pip install -e .`` or the wheel): spwrap loads
plugins from entry points, not from the source tree.
"""

from __future__ import annotations

import importlib.metadata as md
import sqlite3

import pytest
import yaml

import spwrap_capture
from spwrap import SpwrapError, api


def test_spwrap_lists_the_pack_and_the_sampler_with_this_distribution():
    listed = api.plugins()
    version = md.version("spwrap-capture")
    assert version == spwrap_capture.__version__
    row = {"package": "spwrap-capture", "version": version}
    assert {"name": "capture", **row} in listed["env_packs"]
    assert {"name": "recent_weighted", **row} in listed["samplers"]


def test_a_tiny_run_trains_end_to_end(tmp_path):
    summary = api.run(
        [
            "env=capture",
            "sampler=recent_weighted",
            "sampler.power=2",
            "sampler.scripted=raider",
            "sampler.scripted_ratio=0.5",
            "env.n_blue=3",
            "env.max_cycles=8",
            "rounds=1",
            "steps_per_round=64",
            "n_envs=2",
            "algo.n_epochs=1",
            f"run_dir={tmp_path}/run",
        ]
    )
    assert summary["versions"] == 4 and summary["episodes"] > 0
    assert set(summary["teams"]) == {"red", "blue"}
    config = yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())
    assert config["env"]["name"] == "capture" and config["env"]["n_blue"] == 3
    assert config["sampler"]["name"] == "recent_weighted" and config["sampler"]["power"] == 2.0
    conn = sqlite3.connect(tmp_path / "run" / "run.db")
    winners = {w for (w,) in conn.execute("SELECT winner FROM episodes")}
    picks = [v for (v,) in conn.execute("SELECT opponent_version FROM picks")]
    conn.close()
    assert winners <= {"red", "blue", None}
    assert "scripted:raider" in picks  # the pack's bot, mixed in by the sampler's parameters
    assert any(v.startswith(("red-", "blue-")) for v in picks)  # and archived versions


@pytest.mark.parametrize(
    "key, value", [("env.width", "7"), ("sampler.power", "-1"), ("env.n_green", "2")]
)
def test_bad_values_are_refused_before_training(tmp_path, key, value):
    with pytest.raises(SpwrapError, match=key.split(".")[1]):
        api.run(
            ["env=capture", "sampler=recent_weighted", f"{key}={value}", f"run_dir={tmp_path}/run"]
        )
    assert not (tmp_path / "run").exists()
