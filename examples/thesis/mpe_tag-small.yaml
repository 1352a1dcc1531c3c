# The sampler comparison on MPE simple_tag with the thesis' settings (1 vs 1, continuous
# actions, 1000-cycle episodes that end on a catch), small scale: 4 rounds x 8,192 steps per
# team. mpe_tag has no batched core (every env copy is stepped in Python), so its rollouts
# are slower than the arena's. Not yet run or timed for docs/results.md.
#
#   spwrap sweep --config examples/thesis/mpe_tag-small.yaml sweep_dir=sweeps/thesis-mpe-small
base:
  env: mpe_tag
  algo: ppo
  rounds: 4
  steps_per_round: 8192
  n_envs: 8
grid:
  sampler:
    - latest
    - uniform
    - {name: delta_uniform, delta: 2}  # the default delta 10 spans every version here: uniform
    - cyclic
    - reverse_cyclic
    - gauss
    - pfsp
    - competitive
    - ensemble
    - {name: population, population_size: 2}
  seed: [0, 1, 2]
threads: 1
