"""The scripted bot check: every bot an env pack ships, built for each team, acting on that
team's observations in its action space, the same for the same seed."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import gymnasium as gym
import numpy as np

from spwrap.plugins.envpack import EnvPack, Opponent


def check_scripted_bots(
    pack: EnvPack,
    params: Any = None,
    resets: int = 3,
    seed: int = 7,
    seeded_noise: bool = False,
    package: str | None = None,
) -> None:
    """Check an env pack's scripted bots (``pack.scripted_opponents(params)``).

    The pack ships at least one bot, and ``scripted_roles`` names only its bots, each for
    one of the pack's teams. Each factory is defined in ``package`` (the gauntlet hashes a
    reference with the version of the package its factory is in). Then, for every bot and
    every team, ``factory(team, obs_space, act_space, seed)`` must return an
    :class:`~spwrap.plugins.envpack.Opponent` that acts on a batch of the team's observations (one
    row per agent of the team, after ``resets`` resets of the env) with an array of one
    action per row: shape ``(rows, *space.shape)``, a dtype that casts safely to the
    space's, each action in its agent's space, with ``deterministic`` true and false.
    Deterministic actions repeat and do not depend on the seed; two bots made with the
    same seed act alike, call after call.

    Args:
        pack: the env pack instance.
        params: its parameters (the defaults if omitted); a dict or a ``pack.Params``.
        resets: resets of the env (seeds ``0 .. resets - 1``) whose observations are the rows.
        seed: the bots' seed (``seed + 1`` for the bot that must act alike deterministically).
        seeded_noise: the bots' actions with ``deterministic=False`` depend on their seed:
            a bot of ``seed + 1`` must act otherwise than one of ``seed`` on the rows.
        package: the top-level package the factories are defined in; the pack's own if
            omitted.
    """
    if params is None or isinstance(params, dict):
        params = pack.params(params)
    bots = pack.scripted_opponents(params)
    assert bots, f"env pack {pack.name!r} ships no scripted bot (scripted_opponents is empty)"
    env = pack.make_env(params)
    try:
        teams = pack.team_spec(params).resolve(env.possible_agents)
        for name, team in pack.scripted_roles(params).items():
            assert name in bots, f"scripted_roles names {name!r}, not a bot of {sorted(bots)}"
            assert team in teams, f"scripted_roles: bot {name!r} is for {team!r}, not a team"
        package = package or type(pack).__module__.split(".")[0]
        for name, factory in bots.items():
            fn = getattr(factory, "func", factory)  # a functools.partial names its function
            module = getattr(fn, "__module__", None) or ""
            assert module.split(".")[0] == package, (
                f"bot {name!r}: its factory is in {module!r}, not in package {package!r} "
                f"(the gauntlet hashes a reference with its factory's package version)"
            )
        observations = [env.reset(seed=s)[0] for s in range(resets)]
        for team, agents in teams.items():
            rowed = [(a, obs[a]) for obs in observations for a in agents if a in obs]
            assert rowed, f"team {team!r} has no observation after reset()"
            rows = np.stack([o for _, o in rowed])
            spaces = [env.action_space(a) for a, _ in rowed]
            obs_space, act_space = env.observation_space(agents[0]), env.action_space(agents[0])
            for name, factory in bots.items():
                at = f"bot {name!r} for {team!r}"
                a, b, c = (factory(team, obs_space, act_space, s) for s in (seed, seed, seed + 1))
                assert isinstance(a, Opponent), (
                    f"{at}: the factory made a {type(a).__name__}, not an Opponent"
                )
                quiet = _act(a, rows, True, spaces, at)
                again = _act(a, rows, True, spaces, at)
                assert np.array_equal(quiet, again), f"{at}: deterministic actions change"
                other = _act(c, rows, True, spaces, at)
                assert np.array_equal(quiet, other), (
                    f"{at}: deterministic actions depend on the seed ({seed} vs {seed + 1})"
                )
                _act(b, rows, True, spaces, at)  # b calls as a did, to draw alike
                _act(b, rows, True, spaces, at)
                for call in range(2):
                    noisy = _act(a, rows, False, spaces, at)
                    twin = _act(b, rows, False, spaces, at)
                    assert np.array_equal(noisy, twin), (
                        f"{at}: two bots of seed {seed} act differently "
                        f"(deterministic=False, call {call + 1})"
                    )
                    if seeded_noise and call == 0:
                        assert not np.array_equal(noisy, _act(c, rows, False, spaces, at)), (
                            f"{at}: bots of seeds {seed} and {seed + 1} act alike "
                            f"(deterministic=False)"
                        )
    finally:
        env.close()


def _act(
    bot: Opponent, rows: np.ndarray, deterministic: bool, spaces: list[gym.Space[Any]], at: str
) -> np.ndarray:
    """``bot``'s actions on ``rows``, checked against the space of each row's agent."""
    acts = bot.act(rows, deterministic)
    how = f"{at} (deterministic={deterministic})"
    assert isinstance(acts, np.ndarray), f"{how}: act() returned {type(acts).__name__}"
    assert len(acts) == len(rows), f"{how}: {len(acts)} actions for {len(rows)} rows"
    space = spaces[0]
    if space.shape is not None:
        want = (len(rows), *space.shape)
        assert acts.shape == want, f"{how}: actions of shape {acts.shape}, not {want}"
    if space.dtype is not None:
        assert np.can_cast(acts.dtype, space.dtype), (
            f"{how}: actions of dtype {acts.dtype} do not cast safely to {space.dtype}"
        )
    for i, (act, row_space) in enumerate(zip(acts, spaces)):
        assert row_space.contains(act), (
            f"{how}: action {np.asarray(act).tolist()} of row {i} not in {row_space}"
        )
    return acts


def make_bot(pack: EnvPack, params: Any, name: str, team: str, seed: int) -> Opponent:
    """Scripted bot ``name`` of ``pack`` (or ``"random"``, a uniformly random policy) made for
    ``team``, in the spaces of the team's first agent."""
    env = pack.make_env(params)
    try:
        agent = pack.team_spec(params).resolve(env.possible_agents)[team][0]
        obs_space, act_space = env.observation_space(agent), env.action_space(agent)
    finally:
        env.close()
    if name == "random":
        from spwrap.policies.frozen import RandomOpponent

        return RandomOpponent(act_space, seed=seed)
    return pack.scripted_opponents(params)[name](team, obs_space, act_space, seed)


def bot_winners(
    pack: EnvPack, params: Any, bots: dict[str, str], seeds: Iterable[int]
) -> list[str | None]:
    """The winner of one episode per seed (reset with it) with every team played by the bot
    ``bots[team]`` (:func:`make_bot`, seeded alike) acting deterministically on its rows: the
    ``winner`` the env puts in its final infos, ``None`` where it names none."""
    out = []
    for seed in seeds:
        env = pack.make_env(params)
        try:
            teams = pack.team_spec(params).resolve(env.possible_agents)
            players = {t: make_bot(pack, params, bots[t], t, seed) for t in teams}
            obs, infos = env.reset(seed=seed)
            while env.agents:
                actions: dict[str, Any] = {}
                for team, agents in teams.items():
                    acts = players[team].act(np.stack([obs[a] for a in agents]), True)
                    actions.update(zip(agents, acts, strict=True))
                obs, _, _, _, infos = env.step(actions)
        finally:
            env.close()
        out.append(next((i["winner"] for i in infos.values() if "winner" in i), None))
    return out


def check_bots_beat_random(
    pack: EnvPack, params: Any, bots: Mapping[str, str], seeds: Iterable[int] = range(4)
) -> None:
    """Each bot of ``bots`` (team -> bot name) wins the episode of every seed against
    ``"random"`` playing every other team (:func:`bot_winners`): the least a scripted
    reference must do to be one.

    Raises:
        AssertionError: naming the bot, its team and the winners it got.
    """
    seeds = list(seeds)
    teams = pack.team_spec(params).names
    for team, bot in bots.items():
        players = {t: bot if t == team else "random" for t in teams}
        winners = bot_winners(pack, params, players, seeds)
        assert winners == [team] * len(seeds), (
            f"bot {bot!r} of team {team!r} against random: winners {winners} over seeds {seeds}"
        )
