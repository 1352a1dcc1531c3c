"""A test kit for plugin authors, as PettingZoo ships ``pettingzoo.test``.

Run your env pack or sampler through the same checks spwrap runs on its own::

    from spwrap.testing import check_env_pack, check_sampler

    def test_my_pack():
        check_env_pack(MyPack())
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium.utils.env_checker import check_env as gym_check_env
from pettingzoo.test import parallel_api_test
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from spwrap.envpack import EnvPack
from spwrap.gym_view import SelfPlayEnv
from spwrap.match import FixedOpponents
from spwrap.policies import RandomOpponent
from spwrap.samplers import SamplerSpec
from spwrap.selfplay import SelfPlayVecEnv
from spwrap.store import VersionInfo


def check_env_pack(pack: EnvPack, params: Any = None, steps: int = 200, num_cycles: int = 100,
                   warnings_as_errors: bool = True) -> None:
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
        opponents = {t: RandomOpponent(probe.action_space(agents[0]), seed=0)
                     for t, agents in teams.items() if t != team}
        venv = SelfPlayVecEnv([lambda: pack.make_env(params)] * 2, teams, team,
                              FixedOpponents(opponents), outcome=pack.outcome)
        venv.seed(0)
        obs = venv.reset()
        assert obs.shape == (venv.num_envs, *venv.observation_space.shape)
        for _ in range(steps):
            actions = np.stack([venv.action_space.sample() for _ in range(venv.num_envs)])
            obs, rewards, dones, infos = venv.step(actions)
            assert np.all(np.isfinite(rewards)), "rewards must be finite"
            for done, info in zip(dones, infos):
                if done:
                    assert "terminal_observation" in info and "outcome" in info
                    winner = info["outcome"]["winner"]
                    assert winner is None or winner in teams, f"unknown winner {winner!r}"
        venv.close()
        if len(teams[team]) == 1:  # the one-copy gymnasium view, for one-agent teams
            view = SelfPlayEnv(pack.make_env(params), teams, team, FixedOpponents(opponents),
                               outcome=pack.outcome)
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


def synthetic_versions(n: int, team: str = "prey", populations: int = 1) -> list[VersionInfo]:
    """``n`` rounds of fake version metadata per population, oldest first (for sampler tests)."""
    out = []
    for r in range(n):
        for p in range(populations):
            out.append(VersionInfo(id=f"{team}-p{p}-v{r:04d}", team=team, population=p, idx=r,
                                   round=r - 1, timesteps=r * 100, sha256="0" * 64,
                                   path=f"archive/{team}/{team}-p{p}-v{r:04d}.safetensors",
                                   created_at="", metrics={}))
    return out


def check_sampler(spec: SamplerSpec, sizes: Sequence[int] = (1, 2, 10), picks: int = 200,
                  params: dict[str, Any] | None = None) -> None:
    """Check a sampler: picks come from the archive, its state round-trips, it is seeded."""
    for n in sizes:
        versions = synthetic_versions(n)
        ids = {v.id for v in versions}
        a, b = spec.make(params), spec.make(params)
        ra, rb = np.random.default_rng(0), np.random.default_rng(0)
        for _ in range(picks):
            pa, pb = a.pick(versions, ra), b.pick(versions, rb)
            assert pa and all(v.id in ids for v in pa), f"{spec.name} picked outside the archive"
            assert [v.id for v in pa] == [v.id for v in pb], f"{spec.name} is not seeded"
        c = spec.make(params)
        c.load_state_dict(a.state_dict())
        assert c.state_dict() == a.state_dict(), f"{spec.name}: state does not round-trip"
