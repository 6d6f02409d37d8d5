# Ensemble-tuned gains (tuning seed 0 of docs/tuning.md, 'Ensemble results'): the PI and the
# IISMC (options on) tuned alike over the default ensemble of twins of config/twin-sim.yaml,
# budget 40 each. Score them with: smactl reproduce --tuned config/tuned-gains-ensemble.yaml
controller:
  kind: pi
  pi:
    kp: 63.15469144838949
    ki: 21.384691999823765
tuning:
  score: 0.8053882101129004
  evaluations: 40
  budget: 40
  seed: 0
  base_gains:
    pi.kp: 4.5
    pi.ki: 10.0
  date: '2026-12-24T17:01:36Z'
  search: differential evolution, population 5, then compass search (20 of 40)
  twin: config/twin-sim.yaml
  command: python benchmarks/tune_convergence.py (seed 0, budget 40, 2 processes)
  options: paper
  parallel: 2 local process(es)
  score_definition: 'ensemble objective (docs/tuning.md, ''Tuning over an ensemble''):
    0.5 mean + 0.5 CVaR25 of the members'' weighted RMS errors (deg)'
  ensemble: default
  ensemble_members: 12
  plant_runs_per_candidate: 12
  cvar_fraction: 0.25
  cvar_weight: 0.5
  reference_weights:
    ramp 0.05: 1.1586
    ramp 0.067: 0.9252
    ramp 0.1: 0.5848
    sine 0.05: 1.5281
    sine 0.067: 1.3411
    sine 0.1: 1.057
  wall_s: 1161.5
  convergence:
  - - 5
    - 0.916975776757955
  - - 10
    - 0.916975776757955
  - - 15
    - 0.8940963044563242
  - - 20
    - 0.8940963044563242
  - - 24
    - 0.8567542086631077
  - - 28
    - 0.812359455064126
  - - 32
    - 0.812359455064126
  - - 36
    - 0.8053882101129004
  - - 40
    - 0.8053882101129004
---
controller:
  kind: iismc
  smc:
    tr_dot_tau_s: 0.04
    k_switch: 22.96383840459696
    phi: 3.8487720972839705
    lambda_p: 8.861129745535527
    lambda_i: 0.3920776406563686
  iismc:
    ref_ki_per_s: 8.0
    ref_correction_max_deg: 10.0
    estimate_thermal: true
    soft_start_deg_per_s: 20.0
    soft_start_k_per_s: 10.0
  observer_l: 226.11356803403794
tuning:
  score: 0.19976659138114022
  evaluations: 40
  budget: 40
  seed: 0
  base_gains:
    smc.k_switch: 24.0
    smc.phi: 40.0
    smc.lambda_p: 0.0
    smc.lambda_i: 3.0
    observer_l: 2000.0
  date: '2026-12-24T17:13:06Z'
  search: differential evolution, population 10, then compass search (20 of 40)
  twin: config/twin-sim.yaml
  command: python benchmarks/tune_convergence.py (seed 0, budget 40, 2 processes)
  options: all
  parallel: 2 local process(es)
  score_definition: 'ensemble objective (docs/tuning.md, ''Tuning over an ensemble''):
    0.5 mean + 0.5 CVaR25 of the members'' weighted RMS errors (deg)'
  ensemble: default
  ensemble_members: 12
  plant_runs_per_candidate: 12
  cvar_fraction: 0.25
  cvar_weight: 0.5
  reference_weights:
    ramp 0.05: 1.1586
    ramp 0.067: 0.9252
    ramp 0.1: 0.5848
    sine 0.05: 1.5281
    sine 0.067: 1.3411
    sine 0.1: 1.057
  wall_s: 690.1
  convergence:
  - - 10
    - 0.2525246085589019
  - - 20
    - 0.2320075745154423
  - - 30
    - 0.19976659138114022
  - - 40
    - 0.19976659138114022
