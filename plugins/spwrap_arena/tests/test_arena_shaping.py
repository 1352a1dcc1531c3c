"""``env.shaping``: a distance term on top of the arena's reward, zero-sum, off by default,
the same in the one-copy env and the batched core."""

from __future__ import annotations

import numpy as np
import pytest

from spwrap.config import load_config
from spwrap.errors import ConfigError
from spwrap.testing import check_batched_core
from spwrap_arena import ArenaEnv, BatchedArena
from spwrap_arena.batched import ARENA_DIAGONAL
from spwrap_arena.plugin import ArenaPack

STILL = np.zeros(2, dtype=np.float32)


@pytest.mark.parametrize(
    "params",
    [
        {"shaping": 1.0, "randomize": True, "max_cycles": 40},
        {"shaping": 0.5, "n_predators": 2, "n_prey": 3, "randomize": True, "max_cycles": 30},
        {"shaping": 2.0, "reward": "native", "max_cycles": 25},
    ],
)
def test_the_batched_core_agrees_with_the_env_with_shaping(params: dict) -> None:
    check_batched_core(ArenaPack(), params, copies=3, steps=90)


def test_shaping_adds_the_distance_over_the_diagonal_zero_sum() -> None:
    env = ArenaEnv(shaping=2.0)
    env.reset(seed=0)  # fixed starts: centres 1000 mm apart
    _, rewards, *_ = env.step({a: STILL for a in env.agents})
    term = 2.0 * 1000.0 / ARENA_DIAGONAL
    assert rewards["predator_0"] == pytest.approx(-1.0 - term)
    assert rewards["prey_0"] == pytest.approx(1.0 + term)
    assert rewards["predator_0"] + rewards["prey_0"] == pytest.approx(0.0)
    env.set_pose({"prey_0": (1500.0, 1500.0, 0.0)})  # 500 mm: a smaller penalty
    _, closer, *_ = env.step({a: STILL for a in env.agents})
    assert closer["predator_0"] == pytest.approx(-1.0 - 2.0 * 500.0 / ARENA_DIAGONAL)


def test_the_nearest_pair_sets_the_term_for_every_robot() -> None:
    core = BatchedArena(2, n_predators=2, n_prey=2, shaping=1.0, randomize=True)
    core.reset(seed=4)
    out = core.step(np.zeros((2, 4, 2)))
    pos = core.pos
    for b in range(2):
        d = min(np.hypot(*(pos[b, i] - pos[b, j])) for i in (0, 1) for j in (2, 3))
        term = d / ARENA_DIAGONAL
        np.testing.assert_allclose(out.rewards[b], [-1 - term, -1 - term, 1 + term, 1 + term])


def test_no_shaping_is_the_sparse_reward_bit_for_bit() -> None:
    a, b = BatchedArena(4, randomize=True), BatchedArena(4, randomize=True, shaping=0.0)
    a.reset(seed=1)
    b.reset(seed=1)
    rng = np.random.default_rng(0)
    for _ in range(60):
        act = rng.uniform(-1, 1, (4, 2, 2))
        ra, rb = a.step(act).rewards, b.step(act).rewards
        assert ra.tobytes() == rb.tobytes()
        assert set(np.abs(ra).ravel()) <= {0.0, 1.0, 10.0}  # the thesis' sparse values
        done = a.done.copy()
        a.reset_copies(done)
        b.reset_copies(done)


def test_a_negative_shaping_is_refused_in_one_line() -> None:
    with pytest.raises(ConfigError, match="shaping") as err:
        load_config(["env=arena", "env.shaping=-0.5"])
    assert "\n" not in str(err.value)
    assert load_config(["env=arena"]).env.params.shaping == 0.0  # the thesis' sparse reward


def test_the_default_leaves_the_parameters_and_so_the_cache_keys_as_they_were() -> None:
    """The env's parameters are part of every evaluation cache key: at its default,
    ``shaping`` is left out of their dump, so the matches cached before it existed (the
    runs under ``results/``) are still found; a shaped env is another env."""
    pack = ArenaPack()
    assert "shaping" not in pack.params().model_dump(mode="json")
    shaped = pack.params({"shaping": 0.5})
    assert shaped.model_dump(mode="json")["shaping"] == 0.5
    assert shaped.env_kwargs()["shaping"] == 0.5
    assert ArenaEnv(**shaped.env_kwargs()).core.params.shaping == 0.5
