# Where the arena's learning stalls (docs/results.md, "Where learning stalls"): the thesis-scale
# run of arena-full.yaml with the `latest` sampler, once with a shaped reward for the predator
# (env.shaping=1.0: a distance term each step on top of the thesis' sparse reward) and once with
# random starts in training (env.randomize=true, as the evaluation plays). Its baseline, the
# thesis' sparse reward and fixed starts, is arena-full.yaml's sampler=latest group (the same
# config and seeds). The third hypothesis, a weaker bot, needs no training: the page plays the
# baseline's gauntlet again with env.bot_speed=0.5.
#
#   spwrap sweep --config examples/thesis/arena-stall.yaml sweep_dir=sweeps/thesis-arena-stall
base:
  env: arena
  algo: ppo_jax
  sampler: latest
  rounds: 50
  steps_per_round: 30000
  n_envs: 8
grid:
  env:
    - {name: arena, shaping: 1.0}
    - {name: arena, randomize: true}
  seed: [0, 1, 2]
threads: 1
