"""The scripted bots of the shipped env packs, measured: every bot against every bot of the
other role and against a uniformly random policy, as markdown tables of win rates.

Run as ``.venv/bin/python bench/bench_bots.py [--packs arena,mpe_tag,drones] [--episodes 50]``.
For each pack and each start mode it offers (``randomize=true``, and the fixed starts where
the pack has them) every predator-side player (the pack's pursuit bots and ``random``) plays
every prey-side player (its evasion bots and ``random``) for ``--episodes`` episodes, episode
``i`` reset with seed ``--seed + i``, the bots and the random policy seeded from the same
seed. Bots act deterministically with randomized starts (the gauntlet's final-testing mode)
and stochastically (their own seeded noise) with fixed starts, where deterministic play
repeats one episode (shown too, as the third table). A cell is the predator's win rate and the mean episode length; the
winner of an episode is decided by the pack's own outcome rule.

The episodes of a cell run in lockstep: each step, each team's rows of all running episodes go
through one batched ``act`` call, as spwrap's engine calls opponents.
"""

from __future__ import annotations

import argparse
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from spwrap.env.teams import EpisodeResult
from spwrap.plugins.envpack import EnvPack, Opponent
from spwrap.plugins.registry import get_registry
from spwrap.policies.frozen import RandomOpponent

#: Bots that play each role, per pack (the names of ``scripted_opponents``).
ROLES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "arena": (("pursuit",), ("evasion",)),
    "drones": (("pursuit",), ("evasion",)),
    "mpe_tag": (("pursuit",), ("evasion",)),
}
#: The team names of the two roles (every shipped pack calls them so).
PREDATOR, PREY = "predator", "prey"
RANDOM = "random"

Maker = Callable[[str, Any, Any, int], Opponent]


@dataclass
class Cell:
    """The outcome of one pairing: predator wins and episode lengths."""

    wins: int
    episodes: int
    lengths: list[int]

    @property
    def rate(self) -> float:
        return self.wins / self.episodes

    def __str__(self) -> str:
        return f"{self.rate:.2f} ({np.mean(self.lengths):.0f})"


def random_maker(team: str, observation_space: Any, action_space: Any, seed: int) -> Opponent:
    """The uniformly random reference policy."""
    return RandomOpponent(action_space, seed=seed)


def play(
    pack: EnvPack,
    params: Any,
    makers: dict[str, Maker],
    episodes: int,
    seed: int,
    deterministic: bool,
) -> Cell:
    """Play ``episodes`` episodes in lockstep, one player per team; the predator's record.

    Args:
        pack: the env pack.
        params: its validated parameters.
        makers: team -> a factory ``(team, obs_space, act_space, seed) -> Opponent``.
        episodes: how many episodes (episode ``i`` is reset with ``seed + i``).
        seed: the seed of the episodes and of the players.
        deterministic: passed to every ``act`` call.
    """
    envs = [pack.make_env(params) for _ in range(episodes)]
    teams = pack.team_spec(params).resolve(envs[0].possible_agents)
    players = {
        team: makers[team](
            team,
            envs[0].observation_space(agents[0]),
            envs[0].action_space(agents[0]),
            seed,
        )
        for team, agents in teams.items()
    }
    obs = [env.reset(seed=seed + i)[0] for i, env in enumerate(envs)]
    returns: list[dict[str, float]] = [dict.fromkeys(envs[0].possible_agents, 0.0) for _ in envs]
    lengths = [0] * episodes
    results: list[EpisodeResult | None] = [None] * episodes
    while any(r is None for r in results):
        running = [i for i, r in enumerate(results) if r is None]
        actions: list[dict[str, Any]] = [{} for _ in envs]
        for team, agents in teams.items():
            slots = [(i, a) for i in running for a in agents if a in envs[i].agents]
            if not slots:
                continue
            acts = players[team].act(np.stack([obs[i][a] for i, a in slots]), deterministic)
            for (i, a), act in zip(slots, acts, strict=True):
                actions[i][a] = act
        for i in running:
            o, rew, term, _, info = envs[i].step(actions[i])
            obs[i] = o
            lengths[i] += 1
            for a, r in rew.items():
                returns[i][a] += float(r)
            if not envs[i].agents:
                results[i] = EpisodeResult(
                    teams=teams,
                    returns=returns[i],
                    length=lengths[i],
                    terminated={a: bool(t) for a, t in term.items()},
                    final_infos={a: dict(v) for a, v in info.items()},
                )
    for env in envs:
        env.close()
    done = [r for r in results if r is not None]
    wins = sum(pack.outcome(r) == PREDATOR for r in done)
    return Cell(wins, episodes, [r.length for r in done])


def table(
    pack: EnvPack, params: Any, episodes: int, seed: int, deterministic: bool
) -> tuple[list[str], list[str], dict[tuple[str, str], Cell]]:
    """Every predator-side player against every prey-side player."""
    bots = pack.scripted_opponents(params)
    hunters, runners = ROLES[pack.name]
    rows, cols = [*hunters, RANDOM], [*runners, RANDOM]
    makers: dict[str, Maker] = {**bots, RANDOM: random_maker}
    cells = {
        (r, c): play(
            pack, params, {PREDATOR: makers[r], PREY: makers[c]}, episodes, seed, deterministic
        )
        for r in rows
        for c in cols
    }
    return rows, cols, cells


def markdown(rows: Sequence[str], cols: Sequence[str], cells: dict[tuple[str, str], Cell]) -> str:
    """The table: one row per predator-side player, one column per prey-side player."""
    lines = [
        "| predator \\ prey | " + " | ".join(f"`{c}`" for c in cols) + " |",
        "| --- |" + " --- |" * len(cols),
    ]
    for r in rows:
        lines.append(f"| `{r}` | " + " | ".join(str(cells[r, c]) for c in cols) + " |")
    return "\n".join(lines)


def modes(pack: EnvPack) -> list[tuple[str, dict[str, Any], bool]]:
    """``(title, env overrides, deterministic)`` of the start modes the pack offers."""
    if "randomize" not in pack.Params.model_fields:
        return [
            ("random starts (the env's own), deterministic players", {}, True),
            ("random starts (the env's own), stochastic players (the bots' own noise)", {}, False),
        ]
    return [
        (
            "randomized starts (`env.randomize=true`), deterministic players",
            {"randomize": True},
            True,
        ),
        ("fixed starts, stochastic players (the bots' own noise)", {"randomize": False}, False),
        ("fixed starts, deterministic players (bot against bot: one episode, repeated)", {}, True),
    ]


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--packs", default="arena,mpe_tag,drones")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    registry = get_registry()
    print(f"# {platform.platform()}, python {platform.python_version()}, seed {args.seed}")
    print(
        f"# bench/bench_bots.py --packs {args.packs} --episodes {args.episodes} --seed {args.seed}"
    )
    for name in args.packs.split(","):
        pack = registry.env_pack(name)
        for title, overrides, deterministic in modes(pack):
            start = time.perf_counter()
            params = pack.params(overrides)
            rows, cols, cells = table(pack, params, args.episodes, args.seed, deterministic)
            took = time.perf_counter() - start
            print(f"\n## {name}: {title}, {args.episodes} episodes a cell ({took:.0f} s)\n")
            print("Predator win rate (mean episode length in steps).\n")
            print(markdown(rows, cols, cells))


if __name__ == "__main__":
    main()
