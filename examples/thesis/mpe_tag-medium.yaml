# The sampler comparison on MPE simple_tag (1 vs 1, continuous actions, 1000-cycle episodes
# that end on a catch) for docs/results.md, at the scale that fits a 2-core machine in a few
# hours: 12 rounds x 30,000 steps per team (the scale at which docs/backends/ppo_jax.md's
# parity sweep measured a progress score of 0.7-0.8), 10 samplers x 3 seeds, population with
# the thesis' 5 learners a team. `ppo_jax` and mpe_tag's batched core (the default
# `batched: true`, bit-equal to mpe2) make a run about 3 minutes of one core; the thesis'
# own 50 rounds (mpe_tag-full.yaml) would be about 4x that.
#
#   spwrap sweep --config examples/thesis/mpe_tag-medium.yaml sweep_dir=sweeps/thesis-mpe-medium
base:
  env: mpe_tag
  algo: ppo_jax
  rounds: 12
  steps_per_round: 30000
  n_envs: 8
grid:
  sampler:
    - latest
    - uniform
    - {name: delta_uniform, delta: 3}  # the default delta 10 spans most of 12 versions
    - cyclic
    - reverse_cyclic
    - gauss
    - pfsp
    - competitive
    - ensemble
    - {name: population, population_size: 5}
  seed: [0, 1, 2]
threads: 1
