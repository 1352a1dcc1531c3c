env:
  name: arena
  n_predators: 1
  n_prey: 1
  max_cycles: 1000
  predator_speed: 400.0
  prey_speed: 500.0
  randomize: false
  min_separation: 500.0
  reward: thesis
  bot_reaction: 300.0
  bot_speed: 1.0
  bot_turn_gain: 0.65
  bot_noise: 0.05
sampler:
  name: cyclic
  latest_ratio: 0.0
  scripted: []
  scripted_ratio: 0.0
algo:
  name: ppo
  learning_rate: 0.0003
  n_steps: null
  batch_size: 128
  n_epochs: 15
  gamma: 0.95
  gae_lambda: 0.95
  clip_range: 0.25
  ent_coef: 1.0e-05
  vf_coef: 0.5
  max_grad_norm: 0.5
  net_arch:
  - 64
  - 64
  activation: tanh
  device: cpu
teams: {}
team_order: null
rounds: 6
steps_per_round: 10240
save_every: 1
n_envs: 8
population_size: null
batched: true
switch: episode
seed: 0
run_dir: /tmp/thesis/arena-small/sampler-cyclic_seed-0
opponent_cache: 64
elo_k: 16.0
deterministic_opponents: false
threads: 1
check_finite: true
executor: null
max_parallel: null
ray:
  address: null
  num_cpus_per_task: 1.0
