"""Tests of the drones env pack: PettingZoo API, physics, rules, rewards, bots, plugin."""

from __future__ import annotations

import importlib.metadata as md
import math
import warnings

import numpy as np
import pybullet as p
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test
from pydantic import ValidationError

import spwrap_drones
from spwrap.errors import ConfigError
from spwrap.plugins.envpack import EnvPack, Opponent
from spwrap_drones.bots import DroneBot
from spwrap_drones.crazyflie import CF2X
from spwrap_drones.env import ANG_VEL_SCALE, LIN_VEL_SCALE, DronesParallelEnv
from spwrap_drones.plugin import DronesPack, spwrap_register_env_packs

DT = 1 / 48


@pytest.fixture
def make():
    """Make envs and close them all at the end of the test."""
    envs: list[DronesParallelEnv] = []

    def _make(**kwargs) -> DronesParallelEnv:
        env = spwrap_drones.parallel_env(**kwargs)
        envs.append(env)
        return env

    yield _make
    for env in envs:
        env.close()


def run(env, policy, steps):
    """Step ``env`` with ``policy(obs) -> actions`` until it ends or ``steps`` run out."""
    obs, _ = env.reset(seed=0)
    last = None
    for _ in range(steps):
        last = env.step(policy(obs))
        obs = last[0]
        if not env.agents:
            break
    return last


def const(env, **rows):
    """A policy giving each agent a constant action (zeros unless named)."""
    dim = env.action_space(env.possible_agents[0]).shape[0]
    actions = {
        a: np.asarray(rows.get(a, np.zeros(dim)), dtype=np.float32) for a in env.possible_agents
    }
    return lambda obs: {a: actions[a] for a in obs}


def velocity(obs_row):
    return obs_row[6:9] * LIN_VEL_SCALE


# --------------------------------------------------------------------------- PettingZoo API


@pytest.mark.parametrize(
    "kwargs",
    [{}, {"action": "rpm"}, {"n_predators": 2, "n_prey": 3, "randomize": True}],
)
def test_parallel_api(kwargs):
    env = spwrap_drones.parallel_env(**kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(env, num_cycles=300)
    env.close()
    assert env.observation_space("prey_0").shape == (12 * len(env.possible_agents),)


@pytest.mark.parametrize("kwargs", [{}, {"randomize": True, "n_prey": 2}])
def test_parallel_seed(kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_seed_test(lambda: spwrap_drones.parallel_env(**kwargs), num_cycles=200)


def test_spaces_identical_within_team_and_bounded(make):
    env = make(n_predators=2, n_prey=2, action="rpm")
    obs, _ = env.reset(seed=3)
    assert env.action_space("predator_0") == env.action_space("predator_1")
    assert env.action_space("prey_0").shape == (4,)
    assert env.observation_space("prey_0") == env.observation_space("prey_1")
    for agent, row in obs.items():
        assert row.dtype == np.float32
        assert env.observation_space(agent).contains(row)


def test_observation_own_drone_first_then_agent_order(make):
    env = make(n_predators=2, n_prey=1)
    obs, _ = env.reset(seed=0)
    blocks = {a: obs[a].reshape(3, 12) for a in env.possible_agents}
    # Fixed starts: predators at x = -1 (normalised -2/3), prey at x = +1, z at mid-height.
    own = {a: blocks[a][0] for a in env.possible_agents}
    assert own["prey_0"][0] == pytest.approx(2 / 3)
    assert own["predator_0"][0] == pytest.approx(-2 / 3)
    assert all(b[0][2] == pytest.approx(0.0) for b in blocks.values())
    np.testing.assert_array_equal(blocks["predator_0"][1], own["predator_1"])
    np.testing.assert_array_equal(blocks["predator_0"][2], own["prey_0"])
    np.testing.assert_array_equal(blocks["predator_1"][1], own["predator_0"])
    np.testing.assert_array_equal(blocks["prey_0"][1], own["predator_0"])
    np.testing.assert_array_equal(blocks["prey_0"][2], own["predator_1"])


def test_fixed_starts_1v1(make):
    env = make()
    env.reset(seed=0)
    traj = env.trajectory
    np.testing.assert_allclose(traj["predator_0"][0], (-1.0, 0.0, 1.0))
    np.testing.assert_allclose(traj["prey_0"][0], (1.0, 0.0, 1.0))


def test_random_starts_are_seeded_separated_and_inside(make):
    env = make(n_predators=2, n_prey=2, randomize=True, min_separation=0.8)
    starts = []
    for seed in (5, 5, 6):
        env.reset(seed=seed)
        starts.append(np.array([t[0] for t in env.trajectory.values()]))
    np.testing.assert_array_equal(starts[0], starts[1])
    assert not np.allclose(starts[0], starts[2])
    for pts in starts:
        gaps = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.eye(4) * 9
        assert gaps.min() >= 0.8
        assert np.all(np.abs(pts[:, :2]) < 1.5) and np.all((pts[:, 2] > 0) & (pts[:, 2] < 2))


def test_impossible_separation_is_a_config_error(make):
    env = make(n_predators=3, n_prey=3, randomize=True, min_separation=5.0)
    with pytest.raises(ConfigError, match="min_separation"):
        env.reset(seed=0)


# --------------------------------------------------------------------------- physics


def test_hover_rpm_thrust_equals_weight():
    assert 4 * CF2X.kf * CF2X.hover_rpm**2 == pytest.approx(CF2X.mass * 9.8, rel=1e-12)
    assert CF2X.hover_rpm == pytest.approx(14468, abs=1)
    assert CF2X.max_rpm == pytest.approx(21703, abs=1)
    assert 4 * CF2X.max_thrust / CF2X.weight == pytest.approx(2.25)


def test_hover_rpm_holds_the_drone_still(make):
    env = make(action="rpm", max_cycles=200)
    run(env, const(env), 96)  # rpm action 0 = hover rpm, 2 s
    z = env.trajectory["predator_0"][:, 2]
    assert np.abs(z - 1.0).max() < 1e-3


def test_free_fall_accelerates_at_g(make):
    env = make(action="rpm", rpm_range=1.0)  # action -1 -> 0 rpm
    off = -np.ones(4)
    last = run(env, const(env, predator_0=off, prey_0=off), 9)
    assert env.agents  # still falling, not yet on the floor
    t = 9 * DT
    vz = velocity(last[0]["predator_0"])[2]
    assert -vz / t == pytest.approx(9.8, abs=0.2)
    z = env.trajectory["prey_0"][:, 2]
    assert 1.0 - z[-1] == pytest.approx(0.5 * 9.8 * t * t, rel=0.05)


def test_zero_velocity_holds_altitude_for_5_s(make):
    env = make(max_cycles=1000)
    run(env, const(env), 240)
    assert env.agents
    for path in env.trajectory.values():
        assert len(path) == 241
        assert np.abs(path[:, 2] - 1.0).max() < 0.05
        assert np.abs(path[:, :2] - path[0, :2]).max() < 0.05


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_commanded_velocity_reached_within_1_s(make, axis):
    env = make(max_speed=1.0)
    action = np.zeros(3)
    action[axis] = 0.5
    last = run(env, const(env, predator_0=action), 48)
    v = velocity(last[0]["predator_0"])
    assert v[axis] == pytest.approx(0.5, rel=0.1)
    assert np.abs(np.delete(v, axis)).max() < 0.05


def test_controller_tracks_a_diagonal_with_yaw_held(make):
    env = make()
    last = run(env, const(env, predator_0=(0.4, -0.4, 0.2)), 72)
    row = last[0]["predator_0"]
    np.testing.assert_allclose(velocity(row), (0.4, -0.4, 0.2), atol=0.05)
    assert abs(row[5] * math.pi) < 0.05  # yaw
    assert np.abs(row[9:12] * ANG_VEL_SCALE).max() < 0.5


# --------------------------------------------------------------------------- rules


def assert_end(last, winner, reason, terminated=True):
    _, rewards, term, trunc, infos = last
    agents = list(infos)
    assert all(term[a] is terminated and trunc[a] is (not terminated) for a in agents)
    assert all(infos[a]["winner"] == winner and infos[a]["reason"] == reason for a in agents)
    sign = 1.0 if winner == "predator" else -1.0
    for a in agents:
        assert rewards[a] == (sign if a.startswith("predator") else -sign) * 10.0


def test_catch_ends_with_predator_winning(make):
    env = make()
    pack = DronesPack()
    bot = pack.scripted_opponents(pack.params())["pursuit"](
        "predator", env.observation_space("predator_0"), env.action_space("predator_0"), 0
    )
    policy = lambda obs: {  # noqa: E731
        "predator_0": bot.act(obs["predator_0"][None], deterministic=True)[0],
        "prey_0": np.zeros(3, np.float32),
    }
    last = run(env, policy, 400)
    assert not env.agents
    assert_end(last, "predator", "catch")
    traj = env.trajectory
    assert np.linalg.norm(traj["predator_0"][-1] - traj["prey_0"][-1]) < 0.13
    assert np.linalg.norm(traj["predator_0"][-2] - traj["prey_0"][-2]) >= 0.13


@pytest.mark.parametrize("loser, winner", [("prey_0", "predator"), ("predator_0", "prey")])
def test_floor_contact_loses(make, loser, winner):
    env = make(action="rpm", rpm_range=1.0)
    last = run(env, const(env, **{loser: -np.ones(4)}), 100)
    assert_end(last, winner, "crash")
    assert env.trajectory[loser][-1, 2] < 0.02
    assert len(env.trajectory[loser]) < 30  # about 0.45 s of free fall


@pytest.mark.parametrize("loser, winner", [("prey_0", "predator"), ("predator_0", "prey")])
def test_flip_loses(make, loser, winner):
    env = make(action="rpm")
    last = run(env, const(env, **{loser: (-1.0, -1.0, 1.0, 1.0)}), 100)  # roll torque
    assert_end(last, winner, "crash")
    assert abs(last[0][loser][3] * math.pi) > math.pi / 4
    assert env.trajectory[loser][-1, 2] > 0.5  # flipped in the air, not on the floor


@pytest.mark.parametrize(
    "action, check",
    [
        ((1.0, 0.0, 0.0), lambda end: end[0] > 1.5),  # +x wall
        ((0.0, -1.0, 0.0), lambda end: end[1] < -1.5),  # -y wall
        ((0.0, 0.0, 1.0), lambda end: end[2] > 2.0),  # ceiling
    ],
)
def test_leaving_the_box_loses(make, action, check):
    env = make()
    last = run(env, const(env, prey_0=action), 200)
    assert_end(last, "predator", "crash")
    assert check(env.trajectory["prey_0"][-1])


def test_crash_of_both_teams_on_one_step_goes_to_the_prey(make):
    env = make(action="rpm", rpm_range=1.0)
    off = -np.ones(4)
    last = run(env, const(env, predator_0=off, prey_0=off), 100)
    assert_end(last, "prey", "crash")


def test_time_limit_gives_the_prey_the_win(make):
    env = make(max_cycles=20)
    obs, _ = env.reset(seed=0)
    zero = {a: np.zeros(3, np.float32) for a in env.agents}
    for t in range(20):
        last = env.step(zero)
        if t < 19:
            assert last[1] == {"predator_0": -1.0, "prey_0": 1.0}
            assert not any(last[2].values()) and not any(last[3].values())
            assert last[4] == {"predator_0": {}, "prey_0": {}}
    assert_end(last, "prey", "time", terminated=False)
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step(zero)


def test_native_reward_is_distance_shaping(make):
    env = make(reward="native")
    obs, _ = env.reset(seed=0)
    _, rewards, *_ = env.step({a: np.zeros(3, np.float32) for a in env.agents})
    diagonal = math.sqrt(3**2 + 3**2 + 2**2)
    assert rewards["predator_0"] == pytest.approx(-2.0 / diagonal, abs=1e-3)
    assert rewards["prey_0"] == pytest.approx(2.0 / diagonal, abs=1e-3)


def test_missing_action_hovers_and_bad_action_raises(make):
    env = make()
    env.reset(seed=0)
    for _ in range(10):
        env.step({})
    assert np.abs(env.trajectory["prey_0"][-1] - (1.0, 0.0, 1.0)).max() < 1e-3
    with pytest.raises(ValueError, match="3 values"):
        env.step({"prey_0": np.zeros(4)})


# --------------------------------------------------------------------------- render, close


def test_render_rgb_array(make):
    env = make(render_mode="rgb_array", render_size=(96, 64))
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (64, 96, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 3
    red = (frame[..., 0] > 150) & (frame[..., 1] < 90) & (frame[..., 2] < 90)
    assert red.any()  # the predator is in view


def test_close_disconnects_the_client():
    env = DronesParallelEnv()
    client = env._client
    assert p.isConnected(physicsClientId=client)
    env.close()
    env.close()
    assert not p.isConnected(physicsClientId=client)


# --------------------------------------------------------------------------- bots


def test_pursuit_flies_toward_the_nearest_opponent():
    bot = DroneBot("pursuit", "predator", n_predators=1, n_prey=2)
    row = np.zeros(36, np.float32)
    row[12:15] = (0.0, 0.5, 0.0)  # prey_0 at y = +0.75 m
    row[24:27] = (-0.9, 0.0, 0.0)  # prey_1 at x = -1.35 m
    action = bot.act(row[None], deterministic=True)[0]
    np.testing.assert_allclose(action, (0.0, 1.0, 0.0), atol=1e-6)


def test_evasion_flies_away_from_predator_and_walls():
    bot = DroneBot("evasion", "prey", n_predators=1, n_prey=1, reaction=2.0)
    rows = np.zeros((2, 24), np.float32)
    rows[0, 12:15] = (-0.5, 0.0, 0.0)  # predator behind on -x, prey in the centre
    rows[1, 0:3] = (0.95, 0.0, 0.0)  # prey near the +x wall
    rows[1, 12:15] = (0.5, 0.5, 0.0)  # predator on its left-front
    open_space, cornered = bot.act(rows, deterministic=True)
    np.testing.assert_allclose(open_space, (1.0, 0.0, 0.0), atol=1e-6)
    assert cornered[0] < 0 and cornered[1] < 0  # off the wall, away from the predator
    noisy = bot.act(rows, deterministic=False)
    assert noisy.shape == (2, 3) and np.all(np.abs(noisy) <= 1)
    assert not np.allclose(noisy, (open_space, cornered))


def test_bot_for_rpm_actions_keeps_a_drone_flying(make):
    env = make(action="rpm")
    pack = DronesPack()
    params = pack.params({"action": "rpm", "bot_noise": 0.0})
    bots = pack.scripted_opponents(params)
    space = env.observation_space("prey_0"), env.action_space("prey_0")
    evade = bots["evasion"]("prey", *space, 1)
    pursue = bots["pursuit"]("predator", *space, 2)
    policy = lambda obs: {  # noqa: E731
        "predator_0": pursue.act(obs["predator_0"][None])[0],
        "prey_0": evade.act(obs["prey_0"][None])[0],
    }
    run(env, policy, 48)
    assert env.agents  # nobody crashed in a second of rpm flight
    path = env.trajectory["predator_0"]
    assert path[-1, 0] - path[0, 0] > 0.05  # the pursuer moved toward the prey


# --------------------------------------------------------------------------- plugin


def test_plugin_registers_the_pack():
    (pack,) = spwrap_register_env_packs()
    assert isinstance(pack, EnvPack) and pack.name == "drones"
    points = {e.name: e.value for e in md.entry_points(group="spwrap")}
    assert points.get("drones") == "spwrap_drones.plugin"


def test_pack_makes_env_teams_and_bots():
    pack = DronesPack()
    params = pack.params({"n_predators": 2, "n_prey": 1, "box_size": [4, 4, 3]})
    env = pack.make_env(params)
    try:
        assert env.box_size == (4.0, 4.0, 3.0)
        teams = pack.team_spec(params).resolve(env.possible_agents)
        assert teams == {"predator": ["predator_0", "predator_1"], "prey": ["prey_0"]}
        bots = pack.scripted_opponents(params)
        assert set(bots) == {"pursuit", "evasion"}
        obs, _ = env.reset(seed=0)
        for name, team in (("pursuit", "predator"), ("evasion", "prey")):
            agents = teams[team]
            bot = bots[name](team, env.observation_space(agents[0]), env.action_space(agents[0]), 0)
            assert isinstance(bot, Opponent)
            actions = bot.act(np.stack([obs[a] for a in agents]))
            assert actions.shape == (len(agents), 3) and actions.dtype == np.float32
            assert env.action_space(agents[0]).contains(actions[0])
    finally:
        env.close()


@pytest.mark.parametrize(
    "params", [None, {"n_predators": 2, "n_prey": 2, "action": "rpm", "randomize": True}]
)
def test_spwrap_test_kit_accepts_the_pack(params):
    from spwrap.testing import check_env_pack

    check_env_pack(DronesPack(), params, steps=100, num_cycles=100)


def test_params_are_documented_and_validated():
    pack = DronesPack()
    for name, field in pack.Params.model_fields.items():
        assert field.description, name
    with pytest.raises(ValidationError, match="divide"):
        pack.params({"control_hz": 50})
    with pytest.raises(ValidationError):
        pack.params({"action": "torque"})
    with pytest.raises(ValidationError):
        pack.params({"max_cycle": 5})
    with pytest.raises(ConfigError, match="divide"):
        DronesParallelEnv(control_hz=50)
