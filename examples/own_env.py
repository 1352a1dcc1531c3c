"""Self-play on your own PettingZoo env with spwrap as a library, in a few lines.

Two teams of mpe2's simple_tag (any ParallelEnv works) take turns: each trains with SB3 PPO
against a frozen snapshot of the other, which acts for all its agents in one batched call.

    python examples/own_env.py --rounds 3 --steps 4096 --n-envs 8
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass

from mpe2 import simple_tag_v3
from stable_baselines3 import PPO

from spwrap import RandomOpponent, SelfPlayVecEnv, TeamSpec
from spwrap.builtin.sb3 import SB3Learner
from spwrap.envcopy import FixedOpponents


@dataclass
class Args:
    rounds: int = 3
    """alternations of the two teams"""
    steps: int = 4096
    """learner timesteps per team per round"""
    n_envs: int = 8
    """env copies per team"""
    max_cycles: int = 100
    """steps per episode"""
    seed: int = 0


def make_env(max_cycles: int):
    return lambda: simple_tag_v3.parallel_env(
        num_good=1,
        num_adversaries=2,
        num_obstacles=0,
        max_cycles=max_cycles,
        continuous_actions=True,
    )


def main(args: Args) -> dict[str, float]:
    teams = TeamSpec({"predator": "adversary_*", "prey": "agent_*"})
    probe = make_env(args.max_cycles)()
    # Round 0 opponents: uniformly random actions for each team.
    frozen = {
        t: RandomOpponent(probe.action_space(a[0]), seed=args.seed)
        for t, a in teams.resolve(probe.possible_agents).items()
    }
    pools = {t: FixedOpponents(dict(frozen)) for t in frozen}
    models = {}
    for team in frozen:
        venv = SelfPlayVecEnv([make_env(args.max_cycles)] * args.n_envs, teams, team, pools[team])
        models[team] = PPO(
            "MlpPolicy",
            venv,
            n_steps=max(8, args.steps // venv.num_envs),
            batch_size=64,
            seed=args.seed,
            verbose=0,
        )
    returns: dict[str, float] = {}
    for rnd in range(args.rounds):
        for team, model in models.items():
            model.learn(args.steps, reset_num_timesteps=False)
            # Freeze a copy of the new weights and let the other team play against it.
            snapshot = SB3Learner(model).frozen(seed=rnd)
            for other, pool in pools.items():
                if other != team:
                    pool.opponents[team] = snapshot
            episodes = list(model.ep_info_buffer)
            returns[team] = sum(e["r"] for e in episodes) / max(1, len(episodes))
            print(
                f"round {rnd} {team}: mean return {returns[team]:.2f} over {len(episodes)} episodes"
            )
    return returns


def parse(argv: list[str] | None = None) -> Args:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for f in dataclasses.fields(Args):
        parser.add_argument(
            f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default
        )
    return Args(**vars(parser.parse_args(argv)))


if __name__ == "__main__":
    main(parse())
