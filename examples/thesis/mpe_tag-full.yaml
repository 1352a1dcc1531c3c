# The sampler comparison on MPE simple_tag at the thesis' scale (50 rounds x 30,000 steps per
# team), PPO with the thesis defaults; a cluster job (docs/scale.md).
#
#   spwrap sweep --config examples/thesis/mpe_tag-full.yaml sweep_dir=sweeps/thesis-mpe-full
base:
  env: mpe_tag
  algo: ppo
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
