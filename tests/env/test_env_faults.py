"""Faults in the env are named: an env that raises, returns NaN/inf, uses the old gym API or
returns a wrong shape ends with one EnvError line naming the step, the copy and the agent (in
the VecEnvs, the trainer, evaluation and the CLI), never with a traceback."""

from __future__ import annotations

import importlib
import re
import sys
from functools import partial

import gymnasium as gym
import numpy as np
import pytest
from faultkit import error_line, spwrap
from runkit import rows

from spwrap import api
from spwrap.env.copies import FixedOpponents
from spwrap.env.vec.batched import BatchedSelfPlayVecEnv
from spwrap.env.vec.gym_view import SelfPlayEnv
from spwrap.env.vec.selfplay import SelfPlayVecEnv
from spwrap.errors import EnvError
from spwrap.evaluation.engine import EvalRun, MatchRunner, MatchSpec
from spwrap.evaluation.play import play_episode
from spwrap.policies.frozen import RandomOpponent

TEAMS = {"predator": ["predator_0"], "prey": ["prey_0"]}

# A module the pettingzoo pack imports (env.module=faulty_env_mod): two agents, episodes of
# 10 steps, misbehaving as ``fault`` (or the module's FAULT) says at step ``at``.
FAULTY_ENV = """
import gymnasium as gym
import numpy as np
from pettingzoo import ParallelEnv

FAULT = "none"


class Faulty(ParallelEnv):
    metadata = {"name": "faulty_v0"}

    def __init__(self, fault=None, at=5, agent="predator_0", length=10, render_mode=None):
        self.fault = FAULT if fault is None else fault
        if self.fault == "init":
            raise ValueError("boom in init")
        self.at, self.agent, self.length = at, agent, length
        self.possible_agents = ["predator_0", "prey_0"]
        self.agents = []
        self.t = 0
        self.render_mode = render_mode

    def observation_space(self, agent):
        return gym.spaces.Box(-1.0, 1.0, (3,), np.float32)

    def action_space(self, agent):
        return gym.spaces.Discrete(2)

    def _obs(self, agent):
        o = np.full(3, self.t / self.length, dtype=np.float32)
        if self.t == self.at and agent == self.agent:
            if self.fault == "nan_obs":
                o[1] = np.nan
            elif self.fault == "shape":
                o = o[:2]
        return o

    def reset(self, seed=None, options=None):
        if self.fault == "reset":
            raise RuntimeError("boom in reset")
        self.agents, self.t = list(self.possible_agents), 0
        obs = {a: self._obs(a) for a in self.agents}
        if self.fault == "old_reset":
            return obs
        return obs, {a: {} for a in self.agents}

    def step(self, actions):
        self.t += 1
        if self.fault == "step" and self.t == self.at:
            raise ValueError("boom")
        obs = {a: self._obs(a) for a in self.agents}
        rew = {a: 0.1 if a == "predator_0" else -0.1 for a in self.agents}
        if self.fault == "inf_reward" and self.t == self.at:
            rew[self.agent] = float("inf")
        if self.fault == "list_rewards":
            rew = list(rew.values())
        done = self.t >= self.length
        terms = {a: False for a in self.agents}
        if self.fault == "array_flags" and self.t == self.at:
            terms = {a: np.zeros(2, bool) for a in self.agents}
        truncs = {a: done for a in self.agents}
        infos = {a: {} for a in self.agents}
        if done:
            self.agents = []
        if self.fault == "old_step":
            return obs, rew, truncs, infos
        return obs, rew, terms, truncs, infos


def parallel_env(**kwargs):
    return Faulty(**kwargs)
"""

MOD = "faulty_env_mod"


@pytest.fixture
def faulty(tmp_path, monkeypatch):
    """The faulty env module, importable (in this process and, via PYTHONPATH, the CLI's)."""
    d = tmp_path / "mods"
    d.mkdir()
    (d / f"{MOD}.py").write_text(FAULTY_ENV)
    monkeypatch.syspath_prepend(str(d))
    sys.modules.pop(MOD, None)
    mod = importlib.import_module(MOD)
    mod.DIR = d
    yield mod
    sys.modules.pop(MOD, None)


def venv(
    faulty, bad: dict, copies: int = 4, bad_copy: int = 3, learner: str = "predator", **kw
) -> SelfPlayVecEnv:
    fns = [partial(faulty.Faulty, fault="none")] * copies
    fns[bad_copy] = partial(faulty.Faulty, **bad)
    other = "prey" if learner == "predator" else "predator"
    pool = FixedOpponents({other: RandomOpponent(gym.spaces.Discrete(2), seed=0)})
    return SelfPlayVecEnv(fns, TEAMS, learner, pool, **kw)


def steps(v, n: int):
    v.reset()
    out = None
    for _ in range(n):
        out = v.step(np.zeros(v.num_envs, dtype=np.int64))
    return out


# --- SelfPlayVecEnv -------------------------------------------------------------------------
@pytest.mark.parametrize(
    "bad, n, message",
    [
        ({"fault": "step"}, 5, "env raised ValueError('boom') in step() at step 5 of copy 3"),
        ({"fault": "reset"}, 0, "env raised RuntimeError('boom in reset') in reset() of copy 3"),
        ({"fault": "nan_obs"}, 5, "observation of predator_0 is NaN at step 5 of copy 3"),
        (
            {"fault": "nan_obs", "agent": "prey_0"},
            6,  # the opponent's: seen when it acts
            "observation of prey_0 is NaN at step 5 of copy 3",
        ),
        ({"fault": "inf_reward"}, 5, "reward of predator_0 is inf at step 5 of copy 3"),
        (
            {"fault": "inf_reward", "agent": "prey_0"},
            5,
            "reward of prey_0 is inf at step 5 of copy 3",
        ),
        (
            {"fault": "shape"},
            5,
            "observation of predator_0 has shape (2,), not (3,) of its "
            "observation_space, at step 5 of copy 3",
        ),
        (
            {"fault": "old_reset"},
            0,
            "env.reset() of copy 3 returned only the observations, not "
            "(observations, infos): the old gym API",
        ),
        (
            {"fault": "old_step"},
            1,
            "env.step() at step 1 of copy 3 returned 4 values: the old gym API (one done flag)",
        ),
        (
            {"fault": "list_rewards"},
            1,
            "env.step() at step 1 of copy 3 returned its rewards as 2 "
            "values, not a dict keyed by agent",
        ),
    ],
)
def test_selfplay_vecenv_names_the_fault(faulty, bad, n, message):
    v = venv(faulty, bad)
    with pytest.raises(EnvError) as err:
        steps(v, n)
    assert str(err.value).startswith(message), str(err.value)
    assert "\n" not in str(err.value)


def test_an_env_factory_that_raises_names_the_copy(faulty):
    with pytest.raises(
        EnvError, match=re.escape("the env factory of copy 3 raised ValueError('boom in init')")
    ):
        venv(faulty, {"fault": "init"})


def test_nan_after_the_auto_reset_says_so(faulty):
    # at=0: the observation that reset() returns is NaN
    v = venv(faulty, {"fault": "nan_obs", "at": 0})
    with pytest.raises(
        EnvError, match=re.escape("observation of predator_0 is NaN after reset() of copy 3")
    ):
        v.reset()


def test_check_finite_false_lets_nan_and_inf_through(faulty):
    v = venv(faulty, {"fault": "nan_obs"}, check_finite=False)
    obs, *_ = steps(v, 5)
    assert np.isnan(obs[3, 1]) and np.isfinite(obs[:3]).all()
    v = venv(faulty, {"fault": "inf_reward"}, check_finite=False)
    _, rew, *_ = steps(v, 5)
    assert np.isinf(rew[3])


def test_gym_view_names_the_fault(faulty):
    pool = FixedOpponents({"prey": RandomOpponent(gym.spaces.Discrete(2), seed=0)})
    view = SelfPlayEnv(faulty.Faulty(fault="nan_obs", at=2), TEAMS, "predator", pool)
    view.reset(seed=0)
    view.step(0)
    with pytest.raises(
        EnvError, match=re.escape("observation of predator_0 is NaN at step 2 of copy 0")
    ):
        view.step(0)
    view = SelfPlayEnv(
        faulty.Faulty(fault="nan_obs", at=2), TEAMS, "predator", pool, check_finite=False
    )
    view.reset(seed=0)
    view.step(0)
    assert np.isnan(view.step(0)[0][1])


# --- BatchedSelfPlayVecEnv --------------------------------------------------------------------
class TinyCore:
    """A batched core of B copies of a 10-step episode, misbehaving in ``copy`` at ``at``."""

    agents = ["predator_0", "prey_0"]
    observation_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
    action_space = gym.spaces.Discrete(2)
    winner_names = ("predator", "prey", None)

    def __init__(self, n: int = 4, fault: str = "none", copy: int = 2, agent: int = 1, at: int = 5):
        self.n_copies, self.fault, self.copy, self.agent, self.at = n, fault, copy, agent, at
        self.t = np.zeros(n, dtype=np.int64)

    def _obs(self) -> np.ndarray:
        return np.repeat((self.t / 10.0)[:, None, None], 2, 1).repeat(3, 2).astype(np.float32)

    def reset(self, seed=None):
        self.t[:] = 0
        return self._obs()

    def reset_copies(self, mask, seed=None):
        self.t[mask] = 0
        return self._obs()

    def step(self, actions):
        self.t += 1
        if self.fault == "step" and self.t[self.copy] == self.at:
            raise ValueError("boom")
        obs, rew = self._obs(), np.full((self.n_copies, 2), 0.1)
        hit = self.t[self.copy] == self.at
        if self.fault == "nan_obs" and hit:
            obs[self.copy, self.agent, 2] = np.nan
        if self.fault == "inf_reward" and hit:
            rew[self.copy, self.agent] = -np.inf
        if self.fault == "shape":
            obs = obs[:, :, :2]
        done = np.repeat((self.t >= 10)[:, None], 2, 1)
        out = (obs, rew, np.zeros_like(done), done, np.full(self.n_copies, 2))
        return out[:4] if self.fault == "four" else out


@pytest.mark.parametrize(
    "core, message",
    [
        (TinyCore(fault="nan_obs"), "observation of prey_0 is NaN at step 5 of copy 2"),
        (
            TinyCore(fault="nan_obs", agent=0, copy=1),
            "observation of predator_0 is NaN at step 5 of copy 1",
        ),
        (TinyCore(fault="inf_reward"), "reward of prey_0 is -inf at step 5 of copy 2"),
        (
            TinyCore(fault="step"),
            "env raised ValueError('boom') in step() of its batched core of 4 copies",
        ),
        (
            TinyCore(fault="shape"),
            "the batched core's step() returned observations of shape (4, 2, 2), not (4, 2, 3)",
        ),
        (TinyCore(fault="four"), "the batched core's step() returned 4 values, not the 5"),
    ],
)
def test_batched_vecenv_names_the_fault(core, message):
    pool = FixedOpponents({"prey": RandomOpponent(gym.spaces.Discrete(2), seed=0)})
    v = BatchedSelfPlayVecEnv(core, TEAMS, "predator", pool)
    with pytest.raises(EnvError) as err:
        steps(v, 6)
    assert str(err.value).startswith(message), str(err.value)


def test_batched_check_finite_false_lets_nan_through():
    pool = FixedOpponents({"prey": RandomOpponent(gym.spaces.Discrete(2), seed=0)})
    v = BatchedSelfPlayVecEnv(
        TinyCore(fault="nan_obs", agent=0), TEAMS, "predator", pool, check_finite=False
    )
    obs, *_ = steps(v, 5)
    assert np.isnan(obs[2, 2]) and np.isfinite(np.delete(obs, 2, axis=0)).all()


# --- the trainer ---------------------------------------------------------------------------------
def run_args(run_dir, *extra):
    return [
        "env=pettingzoo",
        f"env.module={MOD}",
        "teams.predator=predator_0",
        "teams.prey=prey_0",
        "rounds=1",
        "steps_per_round=64",
        "algo.n_epochs=1",
        "n_envs=2",
        f"run_dir={run_dir}",
        *extra,
    ]


@pytest.mark.parametrize(
    "fault, team, start",
    [
        ("step", "predator", "env raised ValueError('boom') in step() at step 5 of copy 0"),
        ("nan_obs", "predator", "observation of predator_0 is NaN at step 5 of copy 0"),
        ("inf_reward", "prey", "reward of prey_0 is inf at step 5 of copy 0"),
    ],
)
def test_a_fault_during_training_ends_the_run_keeping_its_committed_phases(
    faulty, tmp_path, fault, team, start
):
    run_dir = tmp_path / "r"
    agent = f"{team}_0"
    # the fault hits from the phase of `team` on (prey trains second: the predator's is kept)
    faulty.FAULT = "none"
    args = run_args(run_dir, f"env.kwargs.fault={fault}", f"env.kwargs.agent={agent}")
    if team == "prey":
        args += ["team_order=[prey,predator]"]
    with pytest.raises(EnvError) as err:
        api.run(args)
    msg = str(err.value)
    assert msg.startswith(start), msg
    assert msg.endswith(
        f"; in round 0, team {team}: the run is kept up to its last committed "
        f"phase; fix the env and continue with spwrap resume {run_dir}"
    ), msg
    assert "\n" not in msg
    # nothing of the failed phase is committed: only the initial versions' phase
    assert rows(run_dir, "SELECT seq FROM phases") == [(0,)]
    assert rows(run_dir, "SELECT COUNT(*) FROM episodes") == [(0,)]


def test_any_other_exception_out_of_the_env_is_converted(faulty, tmp_path):
    # terminations that are arrays: no check of EnvCopy names it, bool() fails inside it
    run_dir = tmp_path / "r"
    with pytest.raises(EnvError) as err:
        api.run(run_args(run_dir, "env.kwargs.fault=array_flags"))
    msg = str(err.value)
    assert msg.startswith("stepping the env failed with ValueError('The truth value of an array"), (
        msg
    )
    assert re.search(
        r"\(at copies\.py:\d+ in step\(\)\); in round 0, team predator: the run is "
        r"kept",
        msg,
    ), msg


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the prey trains on inf rewards
def test_check_finite_false_is_passed_to_the_learners_env(faulty, tmp_path):
    # the prey's inf reward reaches only its return while the predator trains
    args = run_args(
        tmp_path / "r",
        "env.kwargs.fault=inf_reward",
        "env.kwargs.agent=prey_0",
        "team_order=[predator,prey]",
        "rounds=1",
    )
    with pytest.raises(EnvError, match=re.escape("reward of prey_0 is inf at step 5 of copy 0")):
        api.run(args)
    api.run(args[:-1] + ["check_finite=false", f"run_dir={tmp_path}/r2"])
    returns = rows(tmp_path / "r2", "SELECT returns FROM episodes WHERE team = 'predator'")
    assert returns and all("Infinity" in r for (r,) in returns)


def test_env_constructor_that_raises_names_the_pack(faulty, tmp_path):
    with pytest.raises(
        EnvError,
        match=re.escape(
            "env pack 'pettingzoo' could not make its env: it raised ValueError('boom in init')"
        ),
    ):
        api.run(run_args(tmp_path / "r", "env.kwargs.fault=init"))
    assert not (tmp_path / "r").exists()


# --- evaluation ----------------------------------------------------------------------------------
@pytest.fixture
def trained(faulty, tmp_path):
    faulty.FAULT = "none"
    run_dir = tmp_path / "r"
    api.run(run_args(run_dir))
    return run_dir


def test_match_runner_names_the_match_and_stores_nothing(faulty, trained):
    faulty.FAULT = "nan_obs"
    with EvalRun(trained) as run:
        pred, prey = run.latest("predator"), run.latest("prey")
        spec = MatchSpec((pred, prey), episodes=3, seed=7)
        with pytest.raises(EnvError) as err:
            MatchRunner(run.env, n_envs=2).play([spec], [run])
    assert str(err.value) == (
        f"observation of predator_0 is NaN at step 5 of copy 0, in the "
        f"match predator {pred.version} vs prey {prey.version}, episode 0 "
        f"(seed 7)"
    )
    assert rows(trained, "SELECT COUNT(*) FROM matches") == [(0,)]
    faulty.FAULT = "step"
    with pytest.raises(
        EnvError,
        match=re.escape(
            "env raised ValueError('boom') in step() at step 5 of copy 0, in the match"
        ),
    ):
        api.tournament(trained, ["every=1", "episodes=1"])


def test_play_names_the_fault_and_the_versions(faulty, trained):
    faulty.FAULT = "inf_reward"
    with EvalRun(trained) as run:
        with pytest.raises(EnvError) as err:
            play_episode(run, render=False, seed=3)
    assert str(err.value).startswith(
        "reward of predator_0 is inf at step 5 of the episode, playing predator predator-p0-v"
    ), str(err.value)
    assert str(err.value).endswith("(seed 3)")


# --- the command line ----------------------------------------------------------------------------
@pytest.mark.slow
def test_cli_fault_is_one_line_and_the_fixed_env_resumes(faulty, tmp_path):
    mod_file = faulty.DIR / f"{MOD}.py"
    mod_file.write_text(FAULTY_ENV.replace('FAULT = "none"', 'FAULT = "step"'))
    env = {"PYTHONPATH": str(faulty.DIR)}
    run_dir = tmp_path / "cli"
    line = error_line(spwrap("run", *run_args(run_dir), "-q", env=env, cwd=tmp_path))
    assert line.startswith(
        "error: env raised ValueError('boom') in step() at step 5 of copy 0; "
        "in round 0, team predator: the run is kept"
    ), line
    assert line.endswith(f"continue with spwrap resume {run_dir}")
    mod_file.write_text(FAULTY_ENV)  # the env fixed
    res = spwrap("resume", run_dir, "-q", env=env, cwd=tmp_path)
    assert res.code == 0, res.stderr[-2000:]
    assert rows(run_dir, "SELECT COUNT(*) FROM phases") == [(3,)]


@pytest.mark.slow
def test_cli_old_gym_api_is_one_line(faulty, tmp_path):
    env = {"PYTHONPATH": str(faulty.DIR)}
    line = error_line(
        spwrap(
            "run",
            *run_args(tmp_path / "r", "env.kwargs.fault=old_step"),
            "-q",
            env=env,
            cwd=tmp_path,
        )
    )
    assert "env.step() at step 1 of copy 0 returned 4 values: the old gym API" in line
