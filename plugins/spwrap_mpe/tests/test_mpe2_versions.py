"""mpe_tag on both mpe2 lines: 1.1 (``simple_tag_v3``) and 1.2 (``simple_tag_v4``).

The default tests check the episode rules on the installed release (the lock's); the slow one
installs the other release into a folder of its own, plays the same seeded episodes there and
here, and trains and evaluates a tiny run with it: the same observations, rewards, ends and
winners step for step, so a run's episodes do not depend on the release.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest

import spwrap_mpe
from spwrap_mpe.simple_tag import module_name

#: The release of each line the slow test installs when the other one is locked.
OTHER = {"1.1": "1.2.0", "1.2": "1.1.1"}

#: Plays seeded episodes of the pack and prints them as JSON: every observation, reward,
#: termination, truncation and winner. Run here and with the other release on its path.
PLAY = r"""
import json, sys
import numpy as np
import spwrap_mpe
from importlib.metadata import version
from spwrap_mpe.simple_tag import module_name

out = {"mpe2": version("mpe2"), "module": module_name(), "episodes": []}
for seed, max_cycles, chase in [(0, 40, True), (1, 200, True), (2, 30, False)]:
    env = spwrap_mpe.parallel_env(max_cycles=max_cycles)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    steps = [{a: o.tolist() for a, o in obs.items()}]
    winner = None
    while env.agents:
        # the predator heads for the prey (a catch) or keeps still (the time limit), the prey
        # drifts at random
        pred, prey = env.unwrapped.world.agents
        d = (prey.state.p_pos - pred.state.p_pos) * chase
        move = np.array([0, -d[0], d[0], -d[1], d[1]]).clip(0, 1).astype(np.float32)
        actions = {"adversary_0": move, "agent_0": rng.random(5).astype(np.float32) * 0.3}
        obs, rew, term, trunc, info = env.step(actions)
        steps.append({a: o.tolist() for a, o in obs.items()} | {
            "rew": rew, "term": term, "trunc": trunc})
        winner = next((i["winner"] for i in info.values() if "winner" in i), winner)
    out["episodes"].append({"steps": steps, "winner": winner, "length": len(steps) - 1})
json.dump(out, sys.stdout)
"""

#: A tiny run trained and evaluated with the other release (the pack's whole path).
TRAIN = r"""
import json, sys
from spwrap import api
run = api.run([f"run_dir={sys.argv[1]}", "env=mpe_tag", "env.max_cycles=20", "rounds=1",
               "steps_per_round=64", "n_envs=1", "seed=0"])
table = api.gauntlet(sys.argv[1], ["episodes=2"])
json.dump({"ok": True}, sys.stdout)
"""


def _line() -> str:
    return ".".join(version("mpe2").split(".")[:2])


def test_the_installed_release_is_the_one_the_pack_makes() -> None:
    env = spwrap_mpe.parallel_env(max_cycles=5)
    expected = "mpe2.simple_tag_v4" if _line() != "1.1" else "mpe2.simple_tag_v3"
    assert module_name() == expected
    assert env.unwrapped.metadata["name"] == expected.split(".")[1]


def _placed_env(max_cycles: int, together: bool):
    env = spwrap_mpe.parallel_env(max_cycles=max_cycles)
    env.reset(seed=0)
    pred, prey = env.unwrapped.world.agents
    if together:
        pred.state.p_pos = prey.state.p_pos.copy()
    else:
        pred.state.p_pos[:] = [-0.9, -0.9]
        prey.state.p_pos[:] = [0.9, 0.9]
    return env, {a: env.action_space(a).low * 0 for a in env.agents}


def test_a_catch_on_the_last_cycle_is_a_predator_win() -> None:
    # v4 reports success on the last cycle as a termination, v3 gave the time limit
    # precedence: the pack's own catch test decides, with either release.
    env, zero = _placed_env(max_cycles=1, together=True)
    _, rewards, terms, truncs, infos = env.step(zero)
    assert terms == {"adversary_0": True, "agent_0": True}
    assert truncs == {"adversary_0": False, "agent_0": False}
    assert infos["agent_0"]["winner"] == "predator" and rewards["adversary_0"] > 0


def test_the_time_limit_without_a_catch_is_a_prey_win() -> None:
    env, zero = _placed_env(max_cycles=1, together=False)
    _, rewards, terms, truncs, infos = env.step(zero)
    assert truncs == {"adversary_0": True, "agent_0": True} and not any(terms.values())
    assert infos["agent_0"]["winner"] == "prey" and rewards["agent_0"] > 0


def _play(env: dict[str, str]) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", PLAY], capture_output=True, text=True, env=env, check=False
    )
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout)


@pytest.mark.slow
def test_the_other_mpe2_release_plays_the_same_episodes_and_trains(tmp_path: Path) -> None:
    other = OTHER[_line()]
    target = tmp_path / "mpe2"
    pip = subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(target)]
        + [f"mpe2=={other}"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert pip.returncode == 0, f"could not install mpe2=={other}: {pip.stderr[-1000:]}"
    here = _play(dict(os.environ))
    there_env = dict(os.environ, PYTHONPATH=str(target))
    there = _play(there_env)
    assert there["mpe2"] == other and here["mpe2"] == version("mpe2")
    assert {here["module"], there["module"]} == {"mpe2.simple_tag_v3", "mpe2.simple_tag_v4"}
    winners = [e["winner"] for e in here["episodes"]]
    assert "predator" in winners and "prey" in winners  # both rules were exercised
    for a, b in zip(here["episodes"], there["episodes"], strict=True):
        assert a["winner"] == b["winner"] and a["length"] == b["length"]
        for sa, sb in zip(a["steps"], b["steps"], strict=True):
            assert sa.keys() == sb.keys()
            for key in sa:
                if key in ("rew", "term", "trunc"):
                    assert sa[key] == sb[key]
                else:
                    np.testing.assert_array_equal(sa[key], sb[key])
    trained = subprocess.run(
        [sys.executable, "-c", TRAIN, str(tmp_path / "run")],
        capture_output=True,
        text=True,
        env=there_env,
        check=False,
    )
    assert trained.returncode == 0, trained.stderr[-2000:]
    assert json.loads(trained.stdout) == {"ok": True}
    assert (tmp_path / "run" / "run.db").is_file()
