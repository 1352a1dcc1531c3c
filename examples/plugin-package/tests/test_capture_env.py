"""The capture env pack: spwrap's checks, the rules, and the batched core against the env."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from spwrap import EpisodeResult
from spwrap.testing import check_batched_core, check_env_pack
from spwrap_capture import BatchedCapture, CaptureEnv, CaptureError
from spwrap_capture.core import BLUE_WON, DRAW, RED_WON, RUNNING
from spwrap_capture.plugin import CapturePack, Raider

PARAMS = [
    {},
    {"n_red": 1, "n_blue": 3, "height": 3, "max_cycles": 30},
    {"n_red": 2, "n_blue": 1, "width": 4, "randomize": False},
]


@pytest.mark.parametrize("params", PARAMS)
def test_pack_passes_the_spwrap_checks(params):
    check_env_pack(CapturePack(), params, steps=100, num_cycles=60)


@pytest.mark.parametrize("params", PARAMS)
def test_batched_core_passes_the_spwrap_check(params):
    check_batched_core(CapturePack(), params, copies=4, steps=150)


def test_batched_core_matches_the_env_step_by_step():
    n, seed = 6, 40
    params = {"width": 4, "height": 3, "max_cycles": 25}
    envs = [CaptureEnv(**params) for _ in range(n)]
    obs_e = [e.reset(seed=seed + i)[0] for i, e in enumerate(envs)]
    core = BatchedCapture(n, **params)
    obs_b = core.reset(seed=seed)
    rng = np.random.default_rng(0)
    ends = {RED_WON: 0, BLUE_WON: 0, DRAW: 0}
    for _ in range(300):
        for i, e in enumerate(envs):
            np.testing.assert_array_equal(obs_b[i], np.stack([obs_e[i][a] for a in e.agents]))
        actions = rng.integers(0, 5, size=(n, 4))
        actions[::2, 0] = Raider().act(obs_b[::2, 0])  # red_0 raids in every other copy
        out = core.step(actions)
        obs_b = out.obs
        for i, e in enumerate(envs):
            o, r, te, tr, info = e.step(dict(zip(e.possible_agents, actions[i].tolist())))
            obs_e[i] = o
            assert [r[a] for a in e.possible_agents] == out.rewards[i].tolist()
            assert [te[a] for a in e.possible_agents] == out.terminated[i].tolist()
            assert [tr[a] for a in e.possible_agents] == out.truncated[i].tolist()
            if not e.agents:
                assert info["red_0"]["winner"] == core.winner_names[out.winner[i]]
                ends[int(out.winner[i])] += 1
                obs_e[i] = e.reset()[0]
            else:
                assert out.winner[i] == RUNNING
        obs_b = core.reset_copies(out.winner != RUNNING)
    assert all(count > 0 for count in ends.values()), ends


def test_a_raid_takes_the_flag_home_and_wins():
    env = CaptureEnv(n_red=1, n_blue=1, randomize=False)  # 8 x 5, bases on row 2
    obs, _ = env.reset(seed=0)
    bot, history = Raider(), []
    while env.agents:
        act = {"red_0": int(bot.act(obs["red_0"][None])[0]), "blue_0": 3}  # blue walks away
        obs, rewards, terms, truncs, infos = env.step(act)
        history.append((rewards["red_0"], rewards["blue_0"]))
    # 7 steps to the blue base (the pickup), 4 back to the red half (the capture)
    assert len(history) == 11 and history[6] == (0.1, -0.1) and history[-1] == (1.0, -1.0)
    assert sum(r for r, _ in history) == pytest.approx(1.1)
    assert infos["blue_0"] == {"winner": "red", "captured": True} and terms["red_0"]
    result = EpisodeResult(
        teams={"red": ["red_0"], "blue": ["blue_0"]},
        returns={"red_0": 1.1, "blue_0": -1.1},
        length=11,
        final_infos=infos,
    )
    assert CapturePack().outcome(result) == "red"


def test_a_tag_in_the_enemy_half_sends_the_carrier_home_and_the_flag_back():
    core = BatchedCapture(1, n_red=1, n_blue=1, randomize=False)
    core.reset(seed=0)
    core.pos[0] = [[5, 1], [5, 3]]  # red_0 in the blue half, carrying the blue flag
    core.carrier[0] = [-1, 0]
    out = core.step(np.array([[3, 4]]))  # red up, blue down: both on (5, 2)
    assert core.pos[0].tolist() == [[0, 2], [5, 2]] and core.carrier[0].tolist() == [-1, -1]
    assert out.rewards[0].tolist() == [-0.1, 0.1] and out.winner[0] == RUNNING
    core.pos[0] = [[2, 2], [2, 2]]  # the same cell in the red half: blue_0 is tagged
    core.step(np.zeros((1, 2), dtype=np.int64))
    assert core.pos[0].tolist() == [[2, 2], [7, 2]]


def test_both_captures_in_one_step_and_the_time_limit_are_draws():
    core = BatchedCapture(2, n_red=1, n_blue=1, randomize=False, max_cycles=3)
    core.reset(seed=0)
    core.pos[0] = [[4, 0], [3, 4]]  # each carrier one step from home
    core.carrier[0] = [1, 0]
    out = core.step(np.array([[2, 2], [0, 0]]))
    assert out.winner.tolist() == [DRAW, RUNNING] and out.terminated[0].all()
    assert out.rewards[0].tolist() == [0.0, 0.0]
    for _ in range(2):
        out = core.step(np.zeros((2, 2), dtype=np.int64))
    assert out.winner.tolist() == [DRAW, DRAW] and out.truncated[1].all()
    assert not out.truncated[0].any() and out.terminated[0].all()  # copy 0 stayed frozen
    env = CaptureEnv(n_red=1, n_blue=1, max_cycles=2)
    env.reset(seed=1)
    env.step({})
    *_, truncs, infos = env.step({})
    assert truncs["red_0"] and infos["red_0"] == {"winner": None, "captured": False}
    result = EpisodeResult(
        teams={"red": ["red_0"], "blue": ["blue_0"]},
        returns={"red_0": 0.1, "blue_0": -0.1},
        length=2,
        final_infos=infos,
    )
    assert CapturePack().outcome(result) is None  # a draw, whatever the returns


def test_finished_copies_stay_frozen_until_reset():
    core = BatchedCapture(2, max_cycles=2)
    core.reset(seed=3)
    core.step(np.ones((2, 4), dtype=np.int64))
    out = core.step(np.ones((2, 4), dtype=np.int64))
    frozen = core.pos.copy()
    out = core.step(np.ones((2, 4), dtype=np.int64))
    assert (core.pos == frozen).all() and (out.rewards == 0).all() and out.truncated.all()
    obs = core.reset_copies(np.array([True, False]))
    assert core.steps.tolist() == [0, 2] and (obs[1] == out.obs[1]).all()


def test_observations_are_in_the_own_frame():
    env = CaptureEnv(n_red=2, n_blue=2, randomize=False)
    obs, _ = env.reset(seed=0)
    # fixed starts are mirror images, so each red agent sees what its blue twin sees
    np.testing.assert_array_equal(obs["red_0"], obs["blue_0"])
    np.testing.assert_array_equal(obs["red_1"], obs["blue_1"])
    assert obs["red_0"].shape == (19,) and obs["red_0"][:3].tolist() == [0.0, 0.25, 0.0]
    bigger = CaptureEnv(n_red=1, n_blue=3).reset(seed=0)[0]["red_0"]
    assert bigger.shape == (25,) and (bigger[9:15] == -1).all()  # 2 unused teammate slots


def test_seeded_resets_repeat_and_differ_by_seed():
    a, b = BatchedCapture(3), BatchedCapture(3)
    np.testing.assert_array_equal(a.reset(seed=7), b.reset(seed=7))
    assert not np.array_equal(a.reset(seed=8), b.reset(seed=7))
    env = CaptureEnv()
    np.testing.assert_array_equal(env.reset(seed=8)[0]["blue_1"], a.obs[0, 3])


def test_bad_input_is_refused():
    core = BatchedCapture(2)
    core.reset(seed=0)
    with pytest.raises(CaptureError, match="integers in 0..4"):
        core.step(np.full((2, 4), 7))
    with pytest.raises(CaptureError, match=r"shape \(2, 4\)"):
        core.step(np.zeros((2, 3), dtype=np.int64))
    with pytest.raises(CaptureError, match="unknown agent"):
        env = CaptureEnv()
        env.reset()
        env.step({"green_0": 1})
    with pytest.raises(ValidationError, match="width must be even"):
        CapturePack().params({"width": 7})
    with pytest.raises(ValidationError):
        CaptureEnv(n_red=0)


def test_render_draws_the_grid():
    env = CaptureEnv(render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (80, 128, 3) and img.dtype == np.uint8
    with pytest.warns(UserWarning, match="render_mode"):
        assert CaptureEnv().render() is None
