"""spwrap.env.batched.core and .one_copy: the copy bookkeeping a pack's batched core inherits,
and the one-copy core behind the PettingZoo API."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils import seeding

from spwrap.env.batched.core import RUNNING, BatchedCore, StepResult
from spwrap.env.batched.one_copy import OneCopyEnv
from spwrap.errors import SpwrapError


class WalkError(SpwrapError):
    pass


class Walk(BatchedCore):
    """Two agents each at a random start in 0..9; a copy ends at 0 (terminal) or after 3."""

    error = WalkError
    winner_names = (None, "low", "late")

    def __init__(self, n_copies: int) -> None:
        super().__init__(n_copies)
        self.agents, self.n_agents = ["a", "b"], 2
        self.observation_space = spaces.Box(0.0, 10.0, (1,), np.float32)
        self.action_space = spaces.Box(0.0, 20.0, (), np.float32)
        self.max_cycles = 3
        self.x = np.zeros((n_copies, 2))
        self.restarted: list[int] = []
        self.obs = self._observe_copies(np.arange(n_copies))

    def _restart(self, idx: np.ndarray) -> None:
        self.restarted += idx.tolist()
        for i in idx:
            self.x[i] = self.rng(int(i)).integers(0, 10, size=2)

    def _observe_copies(self, idx: np.ndarray) -> np.ndarray:
        return self.x[idx, :, None].astype(np.float32)

    def step(self, actions: np.ndarray) -> StepResult:
        live = ~self.done
        self.x = np.where(live[:, None], np.maximum(self.x - actions, 0), self.x)
        self.steps = self.steps + live
        low = (self.x == 0).any(axis=1) & live
        late = (self.steps >= self.max_cycles) & live & ~low
        self._end_copies(low, late)
        self.winner[low], self.winner[late] = 1, 2
        self.obs = self._observe_copies(np.arange(self.n_copies))
        return self._result(np.ones((self.n_copies, 2)) * live[:, None])


def test_copy_i_is_seeded_seed_plus_i_and_goes_on_with_its_stream():
    walk = Walk(3)
    obs = walk.reset(seed=5)
    for i in range(3):
        rng, _ = seeding.np_random(5 + i)
        assert obs[i, :, 0].tolist() == rng.integers(0, 10, size=2).tolist()
    walk.reset_copies(np.array([False, True, False]))  # no seed: copy 1 draws on
    rng, _ = seeding.np_random(6)
    rng.integers(0, 10, size=2)
    assert walk.x[1].tolist() == rng.integers(0, 10, size=2).tolist()


def test_reset_copies_resets_only_the_masked_copies_into_a_new_array():
    walk = Walk(2)
    first = walk.reset(seed=0)
    kept = first.copy()
    walk.step(np.full((2, 2), 20.0))  # every copy ends at 0
    assert walk.done.all() and walk.terminal.all()
    walk.restarted.clear()
    again = walk.reset_copies(np.array([True, False]), seed=0)
    assert walk.restarted == [0] and again is not first
    assert first.tolist() == kept.tolist()  # an earlier result is not changed
    assert again[0].tolist() == kept[0].tolist() and again[1].tolist() == [[0.0], [0.0]]
    assert walk.done.tolist() == [False, True] and walk.winner.tolist() == [RUNNING, 1]
    assert walk.steps.tolist() == [0, 1] and walk.terminal.tolist() == [False, True]


def test_the_result_holds_the_done_flags_of_every_copy_and_a_finished_copy_stays_frozen():
    walk = Walk(2)
    walk.reset(seed=1)
    walk.x[:] = [[5, 5], [1, 5]]
    out = walk.step(np.array([[0.0, 0.0], [1.0, 0.0]]))  # copy 1 reaches 0
    assert out.terminated.tolist() == [[False, False], [True, True]]
    assert not out.truncated.any() and out.winner.tolist() == [0, 1]
    walk.step(np.zeros((2, 2)))
    out = walk.step(np.zeros((2, 2)))  # copy 0 reaches the time limit
    assert out.truncated.tolist() == [[True, True], [False, False]]
    assert out.terminated[1].all() and out.winner.tolist() == [2, 1]
    assert out.rewards[1].tolist() == [0.0, 0.0]  # copy 1 frozen since it ended


def test_bad_arguments_raise_the_cores_own_error():
    with pytest.raises(WalkError, match=r"^n_copies must be at least 1, got 0$"):
        Walk(0)
    with pytest.raises(WalkError, match=r"^mask must have shape \(2,\), got \(3,\)$"):
        Walk(2).reset_copies(np.ones(3, dtype=bool))


def test_a_copy_never_reset_gets_an_unseeded_generator():
    walk = Walk(1)
    assert walk.rng(0) is walk.rng(0)


class WalkEnv(OneCopyEnv):
    error = WalkError
    terminal_info = "low"

    def make_core(self, **params: object) -> Walk:
        return Walk(1)


def test_the_one_copy_env_plays_the_core_behind_the_pettingzoo_api():
    env = WalkEnv()
    assert env.possible_agents == ["a", "b"] and env.agents == []
    assert env.observation_space("a") is env.observation_space("a")
    assert env.action_space("a") is not env.action_space("b")  # a copy per agent
    obs, infos = env.reset(seed=3)
    rng, _ = seeding.np_random(3)
    start = rng.integers(0, 10, size=2)
    assert [obs["a"][0], obs["b"][0]] == start.tolist() and infos == {"a": {}, "b": {}}
    env.max_cycles = 7
    assert env.core.max_cycles == 7 and env.np_random is env.core.rng(0)
    obs, rewards, terms, truncs, infos = env.step({"a": 100.0})  # "b" acts 0
    assert obs["a"][0] == 0.0 and obs["b"][0] == start[1]
    assert rewards == {"a": 1.0, "b": 1.0} and terms == {"a": True, "b": True}
    assert infos == {"a": {"winner": "low", "low": True}, "b": {"winner": "low", "low": True}}
    assert env.agents == [] and not any(truncs.values())


def test_the_one_copy_env_refuses_bad_calls_with_the_packs_error():
    with pytest.raises(WalkError, match=r"^render_mode must be None or 'rgb_array', got 'human'$"):
        WalkEnv(render_mode="human")
    env = WalkEnv()
    with pytest.raises(
        WalkError, match=r"^step\(\) needs a running episode: call reset\(\) first$"
    ):
        env.step({})
    env.reset(seed=0)
    with pytest.raises(WalkError, match=r"^unknown agent 'c'; agents: \['a', 'b'\]$"):
        env.step({"c": 1.0})
