"""Self-play on your own PettingZoo env with spwrap as a library: SelfPlayWrapper.

Two teams of mpe2's simple_tag (any ParallelEnv works) take turns training with SB3 PPO;
their opponents are past versions drawn from the run's archive by a sampler. The run
directory is an ordinary spwrap run:

    python examples/own_env.py --rounds 3 --steps 4096 --run-dir runs/own_env
    spwrap tournament runs/own_env && spwrap report runs/own_env
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass
from functools import partial

try:  # mpe2 1.2 renamed simple_tag_v3 to simple_tag_v4
    from mpe2 import simple_tag_v4 as simple_tag
except ImportError:
    from mpe2 import simple_tag_v3 as simple_tag
from stable_baselines3 import PPO

from spwrap import SelfPlayWrapper


@dataclass
class Args:
    rounds: int = 3
    """turns of each team"""
    steps: int = 4096
    """learner timesteps per team per round"""
    save_every: int = 2048
    """timesteps between two versions added to the archive"""
    n_envs: int = 8
    """env copies per team"""
    max_cycles: int = 100
    """steps per episode"""
    sampler: str = "pfsp"
    """opponent sampler (spwrap plugins lists them)"""
    run_dir: str = "runs/own_env"
    seed: int = 0


def main(args: Args) -> None:
    env_fn = partial(  # recorded by name in the run, so spwrap's commands can rebuild it
        simple_tag.parallel_env,
        num_good=1,
        num_adversaries=2,
        num_obstacles=0,
        max_cycles=args.max_cycles,
        continuous_actions=True,
    )
    teams = {"predator": "adversary_*", "prey": "agent_*"}
    sp = SelfPlayWrapper(
        env_fn, teams, args.sampler, run_dir=args.run_dir, n_envs=args.n_envs, seed=args.seed
    )
    with sp:
        models = {}
        for team in teams:
            venv = sp.vec_env(team)
            n_steps = max(8, args.save_every // venv.num_envs)
            models[team] = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=64, seed=args.seed)
            sp.add_version(team, models[team])  # round -1: the untrained policy
        for rnd in range(args.rounds):
            for team, model in models.items():
                cb = sp.callback(team, save_every=args.save_every)
                model.learn(args.steps, callback=cb, reset_num_timesteps=False)
                print(f"round {rnd} {team}: added {', '.join(cb.added)}")


def parse(argv: list[str] | None = None) -> Args:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for f in dataclasses.fields(Args):
        parser.add_argument(
            f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default
        )
    return Args(**vars(parser.parse_args(argv)))


if __name__ == "__main__":
    main(parse())
