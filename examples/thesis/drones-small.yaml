# The sampler comparison with Crazyflie quadcopters in PyBullet (1 vs 1), at a smaller scale
# than the others (3 rounds x 4,096 steps, 4 copies): every step runs PyBullet's 240 Hz
# physics for two bodies. Not yet run or timed for docs/results.md.
#
#   spwrap sweep --config examples/thesis/drones-small.yaml sweep_dir=sweeps/thesis-drones-small
base:
  env: drones
  algo: ppo
  rounds: 3
  steps_per_round: 4096
  n_envs: 4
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
