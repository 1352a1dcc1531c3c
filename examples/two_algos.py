"""Two teams, two SB3 algorithms, your own loop: PPO predators against SAC prey.

SelfPlayWrapper gives each team a VecEnv whose opponents come from the run's archive; the
loop below trains one team, freezes it into the archive with ``sp.add_version``, then the
other. At the end the run's master tournament (the same as ``spwrap tournament RUN``) says
whether later versions beat earlier ones.

    python examples/two_algos.py --rounds 4 --steps 4096 --run-dir runs/two_algos
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass
from functools import partial

import numpy as np

try:  # mpe2 1.2 renamed simple_tag_v3 to simple_tag_v4
    from mpe2 import simple_tag_v4 as simple_tag
except ImportError:
    from mpe2 import simple_tag_v3 as simple_tag
from stable_baselines3 import PPO, SAC

from spwrap import SelfPlayWrapper, api


@dataclass
class Args:
    rounds: int = 4
    """turns of each team"""
    steps: int = 4096
    """learner timesteps per team per round"""
    n_envs: int = 4
    """env copies per team"""
    max_cycles: int = 50
    """steps per episode"""
    sampler: str = "uniform"
    """opponent sampler (spwrap plugins lists them)"""
    episodes: int = 2
    """episodes per cell of the final tournament"""
    run_dir: str = "runs/two_algos"
    seed: int = 0


def main(args: Args) -> float:
    env_fn = partial(
        simple_tag.parallel_env,
        num_good=1,
        num_adversaries=1,
        num_obstacles=0,
        max_cycles=args.max_cycles,
        continuous_actions=True,
    )
    with SelfPlayWrapper(
        env_fn,
        {"predator": "adversary_*", "prey": "agent_*"},
        sampler=args.sampler,
        run_dir=args.run_dir,
        n_envs=args.n_envs,
        seed=args.seed,
    ) as sp:
        pred_env = sp.vec_env("predator")
        predator = PPO(
            "MlpPolicy", pred_env, n_steps=max(8, 1024 // pred_env.num_envs), seed=args.seed
        )
        prey = SAC("MlpPolicy", sp.vec_env("prey"), buffer_size=50_000, seed=args.seed)
        sp.add_version("predator", predator)
        sp.add_version("prey", prey)
        for rnd in range(args.rounds):
            for team, model in (("predator", predator), ("prey", prey)):
                model.learn(args.steps, reset_num_timesteps=False)
                vid = sp.add_version(team, model)
                wins = np.mean(model.ep_success_buffer) if model.ep_success_buffer else np.nan
                print(f"round {rnd} {team} ({type(model).__name__}): win rate {wins:.2f}, {vid}")
    result = api.tournament(args.run_dir, [f"episodes={args.episodes}"])
    progress = float(result.matrices[0].progress)
    print(f"tournament progress score {progress:.2f} (1: every later version wins)")
    return progress


def parse(argv: list[str] | None = None) -> Args:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for f in dataclasses.fields(Args):
        parser.add_argument(
            f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default
        )
    return Args(**vars(parser.parse_args(argv)))


if __name__ == "__main__":
    main(parse())
