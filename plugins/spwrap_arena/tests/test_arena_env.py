"""Tests of the arena env pack: API conformance, physics, sensors, rules, batch equality, bots."""

from __future__ import annotations

import importlib.metadata as md
import math
import warnings

import numpy as np
import pluggy
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test
from pydantic import ValidationError

import spwrap_arena
from spwrap.env.rewards import thesis_rewards
from spwrap.errors import ConfigError
from spwrap.plugins import hookspecs
from spwrap_arena import ArenaEnv, ArenaError, BatchedArena
from spwrap_arena import plugin as arena_plugin
from spwrap_arena.bots import camera_bearing, evasion, pursuit
from spwrap_arena.physics import ARENA_SIZE, ROBOT_RADIUS, WHEEL_AXLE
from spwrap_arena.plugin import ArenaPack
from spwrap_arena.render import PREDATOR_COLOUR, PREY_COLOUR, WALL_COLOUR
from spwrap_arena.sensors import CAMERA, CENTRE, FLOOR_SCALE, GROUND, IR, SIZE, TIME

STILL = np.zeros(2, dtype=np.float32)
FULL = np.ones(2, dtype=np.float32)
SPIN_LEFT = np.array([-1.0, 1.0], dtype=np.float32)


def fresh(**params: object) -> tuple[ArenaEnv, dict[str, np.ndarray]]:
    env = ArenaEnv(**params)
    obs, _ = env.reset(seed=0)
    return env, obs


def run_bots(env: ArenaEnv, obs: dict, bots: dict) -> tuple[int, dict]:
    """Play until the end with ``bots[agent]`` (None = stand still); return length, infos."""
    steps, infos = 0, {}
    while env.agents:
        actions = {
            a: (bots[a].act(obs[a][None], deterministic=True)[0] if bots.get(a) else STILL)
            for a in env.agents
        }
        obs, _, _, _, infos = env.step(actions)
        steps += 1
    return steps, infos


# ------------------------------------------------------------------ PettingZoo API
@pytest.mark.parametrize(
    "params", [{}, {"randomize": True, "n_predators": 2, "n_prey": 3, "max_cycles": 300}]
)
def test_parallel_api_test_passes_without_warnings(params: dict) -> None:
    env = spwrap_arena.parallel_env(**params)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_api_test(env, num_cycles=1000)
    assert env.max_cycles == 1000


def test_parallel_seed_test_passes_without_warnings() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        parallel_seed_test(lambda: ArenaEnv(randomize=True), num_cycles=300)


def test_spaces_identical_within_team_and_distinct_objects() -> None:
    env = ArenaEnv(n_predators=2, n_prey=2)
    assert env.possible_agents == ["predator_0", "predator_1", "prey_0", "prey_1"]
    spaces = [env.observation_space(a) for a in env.possible_agents]
    assert all(s == spaces[0] for s in spaces) and spaces[0].shape == (24,)
    assert env.action_space("prey_1") == env.action_space("predator_0")
    assert env.action_space("prey_1").shape == (2,)
    assert env.observation_space("prey_0") is env.observation_space("prey_0")


# --------------------------------------------------------------------------- physics
def test_full_wheels_drive_predator_400mm_straight_in_10_steps() -> None:
    env, _ = fresh()
    for _ in range(10):
        env.step({"predator_0": FULL, "prey_0": STILL})
    pose = env.trajectory["predator_0"]
    assert pose.shape == (11, 3)
    np.testing.assert_allclose(pose[-1], [1000.0 + 0.1 * 400 * 10, 1500.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(np.diff(pose[:, 0]), 40.0, atol=1e-9)


@pytest.mark.parametrize(
    "agent,speed,start", [("predator_0", 400.0, 0.0), ("prey_0", 500.0, np.pi)]
)
def test_opposite_wheels_turn_on_the_spot_at_2v_over_axle(
    agent: str, speed: float, start: float
) -> None:
    env, _ = fresh()
    for _ in range(3):
        env.step({agent: SPIN_LEFT})
    pose = env.trajectory[agent]
    rate = 2 * speed / WHEEL_AXLE
    expected = (start + rate * 0.1 * np.arange(4) + np.pi) % (2 * np.pi) - np.pi
    np.testing.assert_allclose(pose[:, 2], expected, atol=1e-12)
    np.testing.assert_allclose(pose[:, :2], np.tile(pose[0, :2], (4, 1)), atol=1e-12)


def test_wall_stops_robot_at_its_radius() -> None:
    env, _ = fresh()
    env.set_pose({"prey_0": (100.0, 1500.0, np.pi)})
    for _ in range(5):
        env.step({"prey_0": FULL})
    np.testing.assert_allclose(env.trajectory["prey_0"][-1], [ROBOT_RADIUS, 1500.0, -np.pi])


def test_teammates_driving_into_each_other_are_put_back() -> None:
    env, _ = fresh(n_predators=2)
    env.set_pose(
        {
            "predator_0": (1000, 1500, 0),
            "predator_1": (1180, 1500, np.pi),
            "prey_0": (2500, 2500, 0),
        }
    )
    _, _, term, trunc, _ = env.step({"predator_0": FULL, "predator_1": FULL, "prey_0": STILL})
    traj = env.trajectory
    np.testing.assert_allclose(traj["predator_0"][-1, :2], [1000, 1500])
    np.testing.assert_allclose(traj["predator_1"][-1, :2], [1180, 1500])
    assert not any(term.values()) and not any(trunc.values())


def test_robots_never_overlap_walls_or_each_other() -> None:
    arena = BatchedArena(64, n_predators=3, n_prey=3, randomize=True, min_separation=250)
    arena.reset(seed=7)
    rng = np.random.default_rng(0)
    wall_hits = contacts = 0
    for _ in range(300):
        forward = rng.uniform(0.2, 1.0, size=(64, 6, 1))
        out = arena.step(np.clip(forward + rng.normal(0, 0.3, (64, 6, 2)), -1, 1))
        pos = arena.pos
        assert (pos >= ROBOT_RADIUS).all() and (pos <= ARENA_SIZE - ROBOT_RADIUS).all()
        d = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1) + np.eye(6) * 1e9
        assert d.min() >= 2 * ROBOT_RADIUS
        wall_hits += int(np.isclose(pos, ROBOT_RADIUS).sum() + np.isclose(pos, 2915.0).sum())
        contacts += int((d < 2 * ROBOT_RADIUS + 20).sum())
        arena.reset_copies(out.winner > 0)
    assert wall_hits > 100 and contacts > 0


# --------------------------------------------------------------------------- sensors
def test_infrared_is_zero_far_from_walls_and_matches_geometry_at_a_wall() -> None:
    env, obs = fresh()
    assert np.all(obs["predator_0"][IR] == 0) and np.all(obs["prey_0"][IR] == 0)
    obs = env.set_pose({"predator_0": (ROBOT_RADIUS + 20, 1500.0, np.pi)})
    ir = obs["predator_0"][IR]
    diagonal = 1 - ((ROBOT_RADIUS + 20) * math.sqrt(2) - ROBOT_RADIUS) / 100
    expected = [0.8, diagonal, 0, 0, 0, 0, 0, diagonal]
    np.testing.assert_allclose(ir, expected, atol=1e-6)
    assert ir[0] > 0.5


def test_infrared_sees_a_robot_ahead_but_not_beside() -> None:
    env, _ = fresh(n_predators=2)
    obs = env.set_pose({"predator_0": (1000, 1500, 0), "predator_1": (1200, 1500, np.pi)})
    # 30 mm gap between the bodies straight ahead; the 45 deg rays miss the other disc.
    np.testing.assert_allclose(obs["predator_0"][IR], [0.7, 0, 0, 0, 0, 0, 0, 0], atol=1e-6)
    np.testing.assert_allclose(obs["predator_1"][IR], [0.7, 0, 0, 0, 0, 0, 0, 0], atol=1e-6)


@pytest.mark.parametrize(
    "bearing_deg,units",
    [(90, {2: 1.0}), (100, {2: 1 - 10 / 45, 3: 10 / 45}), (-30, {7: 2 / 3, 0: 1 / 3})],
)
def test_camera_sees_the_prey_in_the_right_sector(bearing_deg: float, units: dict) -> None:
    env, _ = fresh(n_predators=2)
    b = math.radians(bearing_deg)
    prey = (1500 + 700 * math.cos(b), 1500 + 700 * math.sin(b), 0.0)
    obs = env.set_pose(
        {"predator_0": (1500, 1500, 0), "predator_1": (1500, 2700, 0), "prey_0": prey}
    )
    cam = obs["predator_0"][CAMERA]
    expected = np.zeros(8)
    for k, v in units.items():
        expected[k] = v
    np.testing.assert_allclose(cam, expected, atol=1e-5)
    assert cam.argmax() == round(bearing_deg / 45) % 8
    np.testing.assert_allclose(
        obs["predator_0"][SIZE], 2 * math.asin(85 / 700) / (math.pi / 3), rtol=1e-5
    )
    decoded, seen = camera_bearing(cam[None].astype(np.float64))
    assert seen[0] and decoded[0] == pytest.approx(b, abs=1e-5)
    # one opponent lights units summing to 1: the teammate predator_1 in view is not seen
    assert cam.sum() == pytest.approx(1.0, abs=1e-5)


def test_ground_centre_time_and_bias_values() -> None:
    env, obs = fresh(max_cycles=50)
    o = obs["predator_0"]
    angles = np.radians([45, 135, 225, 315])
    sx, sy = 1000 + 60 * np.cos(angles), 1500 + 60 * np.sin(angles)
    expected = np.hypot(sx - 1500, sy - 1500) / FLOOR_SCALE
    np.testing.assert_allclose(o[GROUND], expected, rtol=1e-6)
    assert o[CENTRE] == pytest.approx(500 / FLOOR_SCALE, rel=1e-6)
    front, back = o[GROUND][[0, 3]], o[GROUND][[1, 2]]
    assert front.max() < back.min()  # facing the centre: the back sensors see lighter floor
    for _ in range(5):
        obs, *_ = env.step({"predator_0": STILL, "prey_0": STILL})
    assert obs["prey_0"][TIME] == pytest.approx(5 / 50) and obs["prey_0"][23] == 1.0
    assert all(env.observation_space(a).contains(obs[a]) for a in obs)


# ----------------------------------------------------------------------------- rules
def test_catch_under_170mm_ends_episode_with_predator_winning() -> None:
    env, _ = fresh()
    env.set_pose({"prey_0": (1200.0, 1500.0, 0.0)})
    _, rew, term, trunc, infos = env.step({"predator_0": STILL, "prey_0": STILL})
    assert not any(term.values())  # 200 mm apart: no catch
    _, rew, term, trunc, infos = env.step({"predator_0": FULL, "prey_0": STILL})  # now 160 mm
    assert term == {"predator_0": True, "prey_0": True}
    assert trunc == {"predator_0": False, "prey_0": False}
    assert rew == thesis_rewards(["predator_0"], ["prey_0"], caught=True, time_up=False)
    assert rew == {"predator_0": 10.0, "prey_0": -10.0}
    assert all(i["winner"] == "predator" for i in infos.values()) and env.agents == []
    with pytest.raises(ArenaError):
        env.step({"predator_0": STILL, "prey_0": STILL})


def test_time_limit_gives_prey_the_win_and_thesis_rewards() -> None:
    env, _ = fresh(max_cycles=20)
    for t in range(1, 21):
        _, rew, term, trunc, infos = env.step({"predator_0": STILL, "prey_0": STILL})
        assert rew == thesis_rewards(["predator_0"], ["prey_0"], caught=False, time_up=t == 20)
        assert not any(term.values()) and all(trunc.values()) == (t == 20)
    assert rew == {"predator_0": -10.0, "prey_0": 10.0}
    assert all(i["winner"] == "prey" for i in infos.values()) and env.agents == []


def test_native_reward_sums_to_one_and_pays_the_quick_predator() -> None:
    env, _ = fresh(max_cycles=20, reward="native")
    env.set_pose({"prey_0": (1300.0, 1500.0, 0.0)})
    total = {"predator_0": 0.0, "prey_0": 0.0}
    while env.agents:
        _, rew, *_ = env.step({"predator_0": FULL, "prey_0": STILL})
        total = {a: total[a] + rew[a] for a in total}
    steps = len(env.trajectory["prey_0"]) - 1
    assert steps == 4  # 300 mm -> 140 mm after 4 steps of 40 mm
    assert total["prey_0"] == pytest.approx(4 / 20) and total["predator_0"] == pytest.approx(
        16 / 20
    )


def test_n_vs_m_fixed_starts_are_spread_and_any_catch_ends_all() -> None:
    env, _ = fresh(n_predators=2, n_prey=3)
    start = {a: env.trajectory[a][0] for a in env.possible_agents}
    np.testing.assert_allclose(start["predator_0"], [1000, 1300, 0])
    np.testing.assert_allclose(start["prey_1"], [2000, 1500, -np.pi])
    env.set_pose({"predator_1": (1000.0, 1700.0, np.pi / 2), "prey_2": (1000.0, 1900.0, 0.0)})
    _, rew, term, _, infos = env.step({})  # 200 mm apart, nobody moves
    assert not any(term.values())
    _, rew, term, _, infos = env.step({"predator_1": FULL})
    assert all(term.values()) and len(term) == 5
    assert rew == thesis_rewards(
        ["predator_0", "predator_1"], ["prey_0", "prey_1", "prey_2"], caught=True, time_up=False
    )


def test_randomized_starts_follow_seed_and_min_separation() -> None:
    env = ArenaEnv(randomize=True, n_predators=3, n_prey=3, min_separation=600)
    env.reset(seed=5)
    a = env.core.pose[0]
    env.reset(seed=5)
    assert np.array_equal(a, env.core.pose[0])
    env.reset()
    assert not np.array_equal(a, env.core.pose[0])
    d = np.linalg.norm(a[:, None, :2] - a[None, :, :2], axis=-1) + np.eye(6) * 1e9
    assert d.min() >= 600


def test_params_are_validated() -> None:
    with pytest.raises(ValidationError):
        ArenaEnv(predator_sped=300)
    with pytest.raises(ValidationError):
        ArenaEnv(prey_speed=2000.0)
    with pytest.raises(ValidationError):
        ArenaEnv(randomize=True, n_predators=16, n_prey=16, min_separation=1400)


# ------------------------------------------------------------------- batched core
def test_batched_matches_single_envs_step_by_step() -> None:
    n, seed = 6, 100
    singles = [ArenaEnv(randomize=True, max_cycles=150) for _ in range(n)]
    obs_s = [e.reset(seed=seed + i)[0] for i, e in enumerate(singles)]
    batch = BatchedArena(n, randomize=True, max_cycles=150)
    obs_b = batch.reset(seed=seed)
    chaser = pursuit("predator", batch.observation_space, batch.action_space, 0)
    rng = np.random.default_rng(1)
    catches = truncations = 0
    wall = False
    for _ in range(200):
        for i, e in enumerate(singles):
            for j, a in enumerate(e.possible_agents):
                np.testing.assert_allclose(obs_b[i, j], obs_s[i][a], rtol=0, atol=1e-6)
        actions = rng.uniform(-0.3, 1.0, size=(n, 2, 2))
        actions[::2, 0] = chaser.act(obs_b[::2, 0], deterministic=True)
        out = batch.step(actions)
        obs_b = out.obs
        for i, e in enumerate(singles):
            o, r, te, tr, info = e.step(dict(zip(e.possible_agents, actions[i], strict=True)))
            obs_s[i] = o
            assert [r[a] for a in e.possible_agents] == out.rewards[i].tolist()
            assert te["prey_0"] == out.terminated[i, 0] and tr["prey_0"] == out.truncated[i, 1]
            if not e.agents:
                assert info["prey_0"]["winner"] == ("predator", "prey")[out.winner[i] - 1]
                catches += te["prey_0"]
                truncations += tr["prey_0"]
                obs_s[i] = e.reset()[0]
        wall |= bool(
            np.isclose(batch.pos, ROBOT_RADIUS).any()
            or np.isclose(batch.pos, ARENA_SIZE - ROBOT_RADIUS).any()
        )
        obs_b = batch.reset_copies(out.winner > 0)
    assert catches >= 1 and truncations >= 1 and wall


def test_batched_freezes_finished_copies_until_reset() -> None:
    batch = BatchedArena(2, max_cycles=3)
    batch.reset(seed=0)
    for _ in range(3):
        out = batch.step(np.ones((2, 2, 2)) * [[[0, 0]], [[0.5, 0.5]]])
    assert out.truncated.all() and out.winner.tolist() == [2, 2]
    frozen, kept = batch.pose, out.obs.copy()
    out = batch.step(np.ones((2, 2, 2)))
    assert np.array_equal(batch.pose, frozen) and (out.rewards == 0).all()
    assert out.truncated.all() and out.winner.tolist() == [2, 2]
    obs = batch.reset_copies(np.array([True, False]))
    assert np.array_equal(kept, out.obs)  # earlier results are not overwritten
    assert batch.steps.tolist() == [0, 3] and obs[0, 0, TIME] == 0 and obs[1, 0, TIME] == 1
    with pytest.raises(ArenaError):
        batch.step(np.zeros((2, 2)))


# ----------------------------------------------------------------------------- bots
def test_pursuit_catches_a_stationary_prey_within_1000_steps() -> None:
    for seed in range(5):
        env = ArenaEnv(randomize=True)
        obs, _ = env.reset(seed=seed)
        bot = pursuit(
            "predator", env.observation_space("predator_0"), env.action_space("predator_0"), seed
        )
        steps, infos = run_bots(env, obs, {"predator_0": bot})
        assert infos["prey_0"]["winner"] == "predator" and steps < 1000


def test_evasion_outlives_a_stationary_prey_against_pursuit() -> None:
    pack = ArenaPack()
    params = pack.params({"randomize": True, "max_cycles": 400})
    bots = pack.scripted_opponents(params)
    lengths = {"still": [], "evasion": []}
    for seed in range(3):
        for kind in lengths:
            env = pack.make_env(params)
            obs, _ = env.reset(seed=seed)
            space, act = env.observation_space("prey_0"), env.action_space("prey_0")
            chaser = bots["pursuit"]("predator", space, act, seed)
            runner = bots["evasion"]("prey", space, act, seed) if kind == "evasion" else None
            steps, _ = run_bots(env, obs, {"predator_0": chaser, "prey_0": runner})
            lengths[kind].append(steps)
    # it keeps still until the pursuit comes within bot_reaction, so a close start can be lost
    assert sum(lengths["evasion"]) > 2 * sum(lengths["still"]) and max(lengths["evasion"]) == 400


def test_bot_noise_and_shape_checks() -> None:
    env, obs = fresh()
    space, act = env.observation_space("prey_0"), env.action_space("prey_0")
    rows = np.stack([obs["predator_0"], obs["prey_0"]])
    bot = evasion("prey", space, act, 3)
    quiet = bot.act(rows, deterministic=True)
    assert quiet.shape == (2, 2) and quiet.dtype == np.float32 and act.contains(quiet[0])
    assert not np.allclose(bot.act(rows), quiet) and np.allclose(bot.act(rows), quiet, atol=0.3)
    with pytest.raises(ConfigError, match="24"):
        pursuit("predator", act, act, 0)


# ----------------------------------------------------------------- render, extras
def test_render_returns_documented_image() -> None:
    env = ArenaEnv(render_mode="rgb_array", render_size=150)
    env.reset(seed=0)
    for _ in range(5):
        env.step({"predator_0": FULL, "prey_0": STILL})
    img = env.render()
    assert img.shape == (150, 150, 3) and img.dtype == np.uint8
    # 50 px per metre / 20: predator now at (1200, 1500) mm -> row 75, col 60
    assert np.array_equal(img[77, 60], PREDATOR_COLOUR)
    assert np.array_equal(img[77, 100], PREY_COLOUR)
    assert img[75, 62].tolist() == [255, 255, 255]  # heading line points +x
    assert np.array_equal(img[0, 0], WALL_COLOUR)
    assert img[75, 75].sum() < img[10, 10].sum()  # dark centre, lighter corners
    with pytest.warns(UserWarning, match="render_mode"):
        assert ArenaEnv().render() is None


def test_trajectory_and_state_follow_the_episode() -> None:
    env, _ = fresh(randomize=True)
    for _ in range(7):
        env.step({a: env.action_space(a).sample() for a in env.agents})
    traj = env.trajectory
    assert set(traj) == {"predator_0", "prey_0"} and traj["prey_0"].shape == (8, 3)
    np.testing.assert_allclose(traj["prey_0"][-1], env.core.pose[0, 1])
    state = env.state()
    assert state.shape == (6,) and state.dtype == np.float32
    assert state[0] == pytest.approx(traj["predator_0"][-1, 0] / 3000, rel=1e-6)


def test_pack_registers_through_the_spwrap_hook_and_entry_point() -> None:
    eps = [ep for ep in md.entry_points(group="spwrap") if ep.name == "arena"]
    assert [ep.value for ep in eps] == ["spwrap_arena.plugin"]
    pm = pluggy.PluginManager(hookspecs.PROJECT_NAME)
    pm.add_hookspecs(hookspecs)
    pm.register(arena_plugin, name="arena")
    pm.check_pending()
    (packs,) = pm.hook.spwrap_register_env_packs()
    pack = packs[0]
    assert isinstance(pack, ArenaPack) and pack.name == "arena"
    params = pack.params({"n_predators": 2})
    env = pack.make_env(params, render_mode="rgb_array")
    teams = pack.team_spec(params).resolve(env.possible_agents)
    assert teams == {"predator": ["predator_0", "predator_1"], "prey": ["prey_0"]}
    assert set(pack.scripted_opponents(params)) == {"pursuit", "evasion"}
    batch = pack.make_batched_env(params, 8)
    assert isinstance(batch, BatchedArena) and batch.reset(seed=1).shape == (8, 3, 24)
    assert all(f.description for f in pack.Params.model_fields.values())
