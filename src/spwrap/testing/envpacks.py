"""The env pack checks: a pack's ParallelEnv and its self-play views, its batched core.

:func:`check_env_pack` runs PettingZoo's API test, a self-play rollout per team and the
gymnasium and SB3 env checkers on a pack; :func:`check_batched_core` steps a pack's batched
core beside its ParallelEnv and asserts the two agree.
"""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import check_env as gym_check_env
from pettingzoo.test import parallel_api_test
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from spwrap.env.copies import FixedOpponents
from spwrap.env.vec.batched import BatchedSelfPlayVecEnv
from spwrap.env.vec.gym_view import SelfPlayEnv
from spwrap.env.vec.selfplay import SelfPlayVecEnv
from spwrap.plugins.envpack import EnvPack, Opponent, agent_observation_spaces
from spwrap.policies.frozen import RandomOpponent


def check_env_pack(
    pack: EnvPack,
    params: Any = None,
    steps: int = 200,
    num_cycles: int = 100,
    warnings_as_errors: bool = True,
) -> None:
    """Check an env pack: the PettingZoo API, its teams, a self-play rollout per team, and
    gymnasium's and SB3's env checkers on the one-copy view of each one-agent team.

    Args:
        pack: the env pack instance.
        params: its parameters (the defaults if omitted); a dict or a ``pack.Params``.
        steps: vectorised steps of the self-play rollout (2 copies, random opponents).
        num_cycles: cycles of PettingZoo's ``parallel_api_test``.
        warnings_as_errors: turn warnings into errors during the API test.
    """
    if params is None or isinstance(params, dict):
        params = pack.params(params)
    assert pack.name, "an env pack needs a name"
    with warnings.catch_warnings():
        if warnings_as_errors:
            warnings.simplefilter("error")
        parallel_api_test(pack.make_env(params), num_cycles=num_cycles)
    probe = pack.make_env(params)
    teams = pack.team_spec(params).resolve(probe.possible_agents)
    for team in teams:
        opponents: dict[str, Opponent] = {
            t: RandomOpponent(probe.action_space(agents[0]), seed=0)
            for t, agents in teams.items()
            if t != team
        }
        venv = SelfPlayVecEnv(
            [lambda: pack.make_env(params)] * 2,
            teams,
            team,
            FixedOpponents(opponents),
            outcome=pack.outcome,
        )
        venv.seed(0)
        obs = np.asarray(venv.reset())
        assert obs.shape == (venv.num_envs, *space_shape(venv.observation_space))
        for _ in range(steps):
            actions = np.stack([venv.action_space.sample() for _ in range(venv.num_envs)])
            _, rewards, dones, infos = venv.step(actions)
            assert np.all(np.isfinite(rewards)), "rewards must be finite"
            for done, info in zip(dones, infos):
                if done:
                    assert "terminal_observation" in info and "outcome" in info
                    winner = info["outcome"]["winner"]
                    assert winner is None or winner in teams, f"unknown winner {winner!r}"
        venv.close()
        if len(teams[team]) == 1:  # the one-copy gymnasium view, for one-agent teams
            view = SelfPlayEnv(
                pack.make_env(params), teams, team, FixedOpponents(opponents), outcome=pack.outcome
            )
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # checker advice (unbounded Box...), not errors
                gym_check_env(view, skip_render_check=True)
                sb3_check_env(view, warn=False)
            view.close()
    probe.close()
    for name, factory in pack.scripted_opponents(params).items():
        env = pack.make_env(params)
        obs, _ = env.reset(seed=0)
        for team, agents in teams.items():
            bot = factory(team, env.observation_space(agents[0]), env.action_space(agents[0]), 0)
            acts = bot.act(np.stack([obs[a] for a in agents]))
            assert len(acts) == len(agents), f"scripted bot {name!r} must act for every row"
            for a, act in zip(agents, acts):
                space = env.action_space(a)
                value = np.asarray(act, dtype=space.dtype)
                value = value.item() if value.ndim == 0 else value
                assert space.contains(value), f"bot {name!r}: action {act} not in {space}"
        env.close()


def check_batched_core(
    pack: EnvPack,
    params: Any = None,
    copies: int = 4,
    steps: int = 300,
    seed: int = 0,
    atol: float = 1e-5,
) -> None:
    """Check an env pack's batched core against its ParallelEnv, step by step.

    First, two cores seeded alike must start alike (a core is seeded, as a run's resume
    needs). Then,
    with each team as the learner, spwrap's batched path (``make_batched_env`` of ``copies``
    copies) and its per-copy path (``copies`` envs from ``make_env``, the pack's ``outcome``)
    get the same seed, the same learner actions and the same seeded random opponents; their
    observations, rewards and dones must agree at every step, and so must each finished
    episode's final observation, truncation flag and outcome (winner, length, returns). At
    least one episode must end. The core's agents and spaces must be the env's.

    Opponents draw their random actions in row order, so the check assumes that agents stay
    in a copy until its episode ends (as the batched-env protocol lays them out).

    Args:
        pack: the env pack instance.
        params: its parameters (the defaults if omitted); a dict or a ``pack.Params``.
        copies: env copies of each path.
        steps: vectorised steps per learner team.
        seed: seed of the envs, the learner actions and the opponents.
        atol: tolerance on observations and rewards (the two paths may round differently).
    """
    if params is None or isinstance(params, dict):
        params = pack.params(params)
    probe = pack.make_env(params)
    core = pack.make_batched_env(params, copies)
    assert core is not None, f"env pack {pack.name!r} has no batched core (make_batched_env)"
    assert core.n_copies == copies, f"the core has {core.n_copies} copies, not {copies}"
    assert list(core.agents) == list(probe.possible_agents), (
        f"the core's agents {list(core.agents)} are not the env's {probe.possible_agents}"
    )
    for agent, own in zip(core.agents, agent_observation_spaces(core)):
        assert probe.observation_space(agent) == own, (
            f"observation space of {agent}: env {probe.observation_space(agent)}, core {own}"
        )
        assert probe.action_space(agent) == core.action_space, (
            f"action space of {agent}: env {probe.action_space(agent)}, core {core.action_space}"
        )
    teams = pack.team_spec(params).resolve(probe.possible_agents)
    probe.close()
    space = core.action_space
    _check_core_seeding(pack, params, teams, copies, seed, atol)
    finished = 0
    for learner in teams:

        def pool(learner: str = learner, space: gym.Space[Any] = space) -> FixedOpponents:
            opponents: dict[str, Opponent] = {
                t: RandomOpponent(space, seed=seed + 1 + i)
                for i, t in enumerate(teams)
                if t != learner
            }
            return FixedOpponents(opponents)

        single = SelfPlayVecEnv(
            [lambda: pack.make_env(params)] * copies, teams, learner, pool(), outcome=pack.outcome
        )
        assert core is not None
        batched = BatchedSelfPlayVecEnv(core, teams, learner, pool())
        single.seed(seed)
        batched.seed(seed)
        np.testing.assert_allclose(
            single.reset(),
            batched.reset(),
            atol=atol,
            err_msg=f"learner {learner!r}: observations after reset()",
        )
        actor = RandomOpponent(single.action_space, seed=seed)
        for step in range(steps):
            actions = actor.act(np.zeros(single.num_envs))
            o1, r1, d1, i1 = single.step(actions)
            o2, r2, d2, i2 = batched.step(actions)
            at = f"learner {learner!r}, step {step}"
            np.testing.assert_allclose(
                np.asarray(o1), np.asarray(o2), atol=atol, err_msg=f"{at}: observations"
            )
            np.testing.assert_allclose(r1, r2, atol=atol, err_msg=f"{at}: rewards")
            np.testing.assert_array_equal(d1, d2, err_msg=f"{at}: dones")
            for slot in np.flatnonzero(d1):
                finished += 1
                a, b = i1[slot], i2[slot]
                where = f"{at}, slot {slot}"
                np.testing.assert_allclose(
                    a["terminal_observation"],
                    b["terminal_observation"],
                    atol=atol,
                    err_msg=f"{where}: final observation",
                )
                assert a["TimeLimit.truncated"] == b["TimeLimit.truncated"], (
                    f"{where}: truncated {a['TimeLimit.truncated']} (env) != "
                    f"{b['TimeLimit.truncated']} (core)"
                )
                for key in ("winner", "length"):
                    assert a["outcome"][key] == b["outcome"][key], (
                        f"{where}: {key} {a['outcome'][key]!r} (env, pack.outcome) != "
                        f"{b['outcome'][key]!r} (core, winner_names)"
                    )
                for key in ("agent_return", "returns"):
                    np.testing.assert_allclose(
                        np.asarray(_numbers(a["outcome"][key])),
                        np.asarray(_numbers(b["outcome"][key])),
                        atol=atol * max(1, steps),
                        err_msg=f"{where}: {key}",
                    )
        single.close()
        batched.close()
        core = pack.make_batched_env(params, copies)
    assert finished, f"no episode ended in {steps} steps: raise steps or lower the episode length"


#: The former name of :func:`check_batched_core` (plugin packages' tests call it).
check_batched_env = check_batched_core


def _check_core_seeding(
    pack: EnvPack,
    params: Any,
    teams: dict[str, list[str]],
    copies: int,
    seed: int,
    atol: float,
) -> None:
    """Two cores of ``copies`` copies seeded with ``seed`` reset to the same observations."""
    learner = next(iter(teams))
    first = []
    for _ in range(2):
        core = pack.make_batched_env(params, copies)
        assert core is not None, f"env pack {pack.name!r} has no batched core (make_batched_env)"
        opponents: dict[str, Opponent] = {
            t: RandomOpponent(core.action_space, seed=seed) for t in teams if t != learner
        }
        venv = BatchedSelfPlayVecEnv(core, teams, learner, FixedOpponents(opponents))
        venv.seed(seed)
        first.append(np.asarray(venv.reset()))
        venv.close()
    np.testing.assert_allclose(
        first[0], first[1], atol=atol, err_msg="two cores seeded alike reset differently"
    )


def space_shape(space: gym.Space[Any]) -> tuple[int, ...]:
    """The shape of a flat space (a Box or a Discrete's ``()``), checked to exist."""
    assert space.shape is not None, f"{space} has no shape"
    return tuple(space.shape)


def _numbers(x: Any) -> list[float]:
    """The numbers of a return or a team -> return dict, in key order."""
    return [float(x[k]) for k in sorted(x)] if isinstance(x, dict) else [float(x)]
