# Learning parity of ppo_jax and SB3's ppo (issue 21): the same runs with each backend, on
# mpe_tag 1 vs 1 (the pack's defaults are the thesis' settings) and on arena, 12 rounds x
# 30,000 steps per team, PPO's thesis defaults (both backends share every parameter and
# default), 3 seeds: 2 packs x 2 backends x 3 seeds = 12 runs. Every 4th round each team's
# newest version plays the gauntlet (random policy and the pack's bots); compare the
# tournament progress and the gauntlet win rates per backend over the seeds:
#
#   spwrap sweep --config examples/ppo_jax/parity.yaml sweep_dir=sweeps/ppo_jax-parity
#   spwrap report sweeps/ppo_jax-parity
base:
  sampler: uniform
  rounds: 12
  steps_per_round: 30000
  n_envs: 8
  eval_every: 4
grid:
  env: [mpe_tag, arena]
  algo: [ppo, ppo_jax]
  seed: [0, 1, 2]
threads: 1
