base:
  sampler:
    name: uniform
  algo:
    name: ppo
  env:
    name: arena
  rounds: 6
  steps_per_round: 10240
  n_envs: 8
grid:
  sampler:
  - latest
  - uniform
  - &id001
    name: delta_uniform
    delta: 3
  - cyclic
  - reverse_cyclic
  - gauss
  - pfsp
  - competitive
  - ensemble
  - &id002
    name: population
    population_size: 2
  seed:
  - 0
  - 1
  - 2
threads: 1
runs:
- name: sampler-latest_seed-0
  values:
    sampler: latest
    seed: 0
- name: sampler-latest_seed-1
  values:
    sampler: latest
    seed: 1
- name: sampler-latest_seed-2
  values:
    sampler: latest
    seed: 2
- name: sampler-uniform_seed-0
  values:
    sampler: uniform
    seed: 0
- name: sampler-uniform_seed-1
  values:
    sampler: uniform
    seed: 1
- name: sampler-uniform_seed-2
  values:
    sampler: uniform
    seed: 2
- name: sampler-name=delta_uniform+delta=3_seed-0
  values:
    sampler: *id001
    seed: 0
- name: sampler-name=delta_uniform+delta=3_seed-1
  values:
    sampler: *id001
    seed: 1
- name: sampler-name=delta_uniform+delta=3_seed-2
  values:
    sampler: *id001
    seed: 2
- name: sampler-cyclic_seed-0
  values:
    sampler: cyclic
    seed: 0
- name: sampler-cyclic_seed-1
  values:
    sampler: cyclic
    seed: 1
- name: sampler-cyclic_seed-2
  values:
    sampler: cyclic
    seed: 2
- name: sampler-reverse_cyclic_seed-0
  values:
    sampler: reverse_cyclic
    seed: 0
- name: sampler-reverse_cyclic_seed-1
  values:
    sampler: reverse_cyclic
    seed: 1
- name: sampler-reverse_cyclic_seed-2
  values:
    sampler: reverse_cyclic
    seed: 2
- name: sampler-gauss_seed-0
  values:
    sampler: gauss
    seed: 0
- name: sampler-gauss_seed-1
  values:
    sampler: gauss
    seed: 1
- name: sampler-gauss_seed-2
  values:
    sampler: gauss
    seed: 2
- name: sampler-pfsp_seed-0
  values:
    sampler: pfsp
    seed: 0
- name: sampler-pfsp_seed-1
  values:
    sampler: pfsp
    seed: 1
- name: sampler-pfsp_seed-2
  values:
    sampler: pfsp
    seed: 2
- name: sampler-competitive_seed-0
  values:
    sampler: competitive
    seed: 0
- name: sampler-competitive_seed-1
  values:
    sampler: competitive
    seed: 1
- name: sampler-competitive_seed-2
  values:
    sampler: competitive
    seed: 2
- name: sampler-ensemble_seed-0
  values:
    sampler: ensemble
    seed: 0
- name: sampler-ensemble_seed-1
  values:
    sampler: ensemble
    seed: 1
- name: sampler-ensemble_seed-2
  values:
    sampler: ensemble
    seed: 2
- name: sampler-name=population+population_size=2_seed-0
  values:
    sampler: *id002
    seed: 0
- name: sampler-name=population+population_size=2_seed-1
  values:
    sampler: *id002
    seed: 1
- name: sampler-name=population+population_size=2_seed-2
  values:
    sampler: *id002
    seed: 2
