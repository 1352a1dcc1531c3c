# The thesis' sampler comparison (chapter 4) on `arena` at the thesis' scale: 50 rounds x
# 30,000 steps per team, PPO with the thesis defaults, 10 samplers x 3 seeds, population with
# the thesis' 5 learners per team. About 25x the small scale's steps (arena-small.yaml).
# `algo: ppo_jax`: PPO with `ppo`'s parameters and defaults, its update one jitted JAX call,
# 5.8x SB3's end to end on this machine with the same learning on arena
# (docs/backends/ppo_jax.md, "Learning parity"), which puts the grid within a few hours of
# 2 cores instead of about a day. On a cluster: `executor=ray ray.address=auto` (docs/scale.md).
#
#   spwrap sweep --config examples/thesis/arena-full.yaml sweep_dir=sweeps/thesis-arena-full
base:
  env: arena
  algo: ppo_jax
  rounds: 50
  steps_per_round: 30000
  n_envs: 8
grid:
  sampler:
    - latest
    - uniform
    - delta_uniform
    - cyclic
    - reverse_cyclic
    - gauss
    - pfsp
    - competitive
    - ensemble
    - {name: population, population_size: 5}
  seed: [0, 1, 2]
threads: 1
