# The thesis' sampler comparison (chapter 4) on `arena`, at a scale this 2-core machine
# trains in under an hour: 10 samplers x 3 seeds, PPO with the thesis defaults.
#
#   spwrap sweep --config examples/thesis/arena-small.yaml sweep_dir=sweeps/thesis-arena-small
#   python scripts/results.py sweeps/thesis-arena-small      # docs/results.md and its figures
#
# Why this scale: 6 rounds x 10,240 steps per team is about 1/25 of the thesis' budget
# (50 x 30,000) and enough for the predator to learn to catch a fleeing prey from the fixed
# starts (measured: its training win rate is 1.00 in round 2 at 15,000 steps a round). n_envs
# 8 on the arena's batched core keeps PPO's rollout at 1,280 steps per copy, so every round
# has whole 1000-step episodes. population trains 2 learners per team (the thesis' 5 would
# cost 5 runs each); its runs therefore see twice the steps per team, which the results page
# says where it compares them.
base:
  env: arena
  algo: ppo
  rounds: 6
  steps_per_round: 10240
  n_envs: 8
grid:
  sampler:
    - latest
    - uniform
    - {name: delta_uniform, delta: 3}  # the default delta 10 spans every version here: uniform
    - cyclic
    - reverse_cyclic
    - gauss
    - pfsp
    - competitive
    - ensemble
    - {name: population, population_size: 2}
  seed: [0, 1, 2]
threads: 1
