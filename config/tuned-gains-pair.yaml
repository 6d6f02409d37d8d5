# Tuned gains of the antagonistic pair for smactl reproduce --pair: two documents, each as
# 'smactl tune --controller pair-iismc|pair-pi -o' wrote it (same search, same budget 60 = 360
# plant runs, seed 0, on the three tuning plants of controller.workflows.pair_fight, never the
# nominal config/plant-pair.yaml they are scored on; the bounds of pair_fight.PAIR_TUNABLE).
# docs/control.md, 'The antagonistic pair: bidirectional Table 2, tuned vs tuned'.
controller:
  kind: pair-iismc
  smc:
    k_switch: 55.3975981928613
    phi: 32.95474095756785
    lambda_p: 50.0
    lambda_i: 8.533773766390723
  observer_l: 1405.790467778218
  bias_temp_c: 49.656128902139784
tuning:
  score: 0.6894071067609784
  evaluations: 60
  budget: 60
  seed: 0
  base_gains:
    smc.k_switch: 24.0
    smc.phi: 40.0
    smc.lambda_p: 0.0
    smc.lambda_i: 3.0
    observer_l: 2000.0
    bias_temp_c: 49.0
  date: '2026-12-24T20:25:22Z'
  search: differential evolution, population 12, then compass search (24 of 60)
  tuning_plants:
  - name: 'asymmetric: A h x1.03 gamma x0.97, B h x0.97 gamma x1.03'
    references:
    - sine 0.05
    - ramp 0.067
    tracker_seed: 1001
    h_scale:
    - 1.03
    - 0.97
    gamma_scale:
    - 0.97
    - 1.03
    t_inf_shift_k: 0.0
  - name: T_inf +2 K
    references:
    - sine 0.067
    - ramp 0.1
    tracker_seed: 1002
    h_scale:
    - 1.0
    - 1.0
    gamma_scale:
    - 1.0
    - 1.0
    t_inf_shift_k: 2.0
  - name: T_inf -2 K
    references:
    - sine 0.1
    - ramp 0.05
    tracker_seed: 1003
    h_scale:
    - 1.0
    - 1.0
    gamma_scale:
    - 1.0
    - 1.0
    t_inf_shift_k: -2.0
  plant_runs_per_candidate: 6
  score_definition: mean RMS error (deg) of Table 2's six references at +-20 deg about
    0, second period, one run each on the tuning plants (not the scoring plant)
  command: smactl tune --controller pair-iismc --budget 60 --seed 0 --workers 1 --no-progress
    -o /tmp/pairtune2/pair-iismc.yaml
  parallel: 1 local process(es)
  wall_s: 813.5
  convergence:
  - - 12
    - 0.8148996276158827
  - - 24
    - 0.7148184358502552
  - - 36
    - 0.6920106146803771
  - - 48
    - 0.690439690460627
  - - 60
    - 0.6894071067609784
---
controller:
  kind: pair-pi
  pi:
    kp: 3459.037887021589
    ki: 1595.0919040549475
  bias_volts: 0.6631379143000818
tuning:
  score: 0.6001241832755646
  evaluations: 60
  budget: 60
  seed: 0
  base_gains:
    pi.kp: 4.5
    pi.ki: 10.0
    bias_volts: 0.0
  date: '2026-12-24T20:34:42Z'
  search: differential evolution, population 6, then compass search (24 of 60)
  tuning_plants:
  - name: 'asymmetric: A h x1.03 gamma x0.97, B h x0.97 gamma x1.03'
    references:
    - sine 0.05
    - ramp 0.067
    tracker_seed: 1001
    h_scale:
    - 1.03
    - 0.97
    gamma_scale:
    - 0.97
    - 1.03
    t_inf_shift_k: 0.0
  - name: T_inf +2 K
    references:
    - sine 0.067
    - ramp 0.1
    tracker_seed: 1002
    h_scale:
    - 1.0
    - 1.0
    gamma_scale:
    - 1.0
    - 1.0
    t_inf_shift_k: 2.0
  - name: T_inf -2 K
    references:
    - sine 0.1
    - ramp 0.05
    tracker_seed: 1003
    h_scale:
    - 1.0
    - 1.0
    gamma_scale:
    - 1.0
    - 1.0
    t_inf_shift_k: -2.0
  plant_runs_per_candidate: 6
  score_definition: mean RMS error (deg) of Table 2's six references at +-20 deg about
    0, second period, one run each on the tuning plants (not the scoring plant)
  command: smactl tune --controller pair-pi --budget 60 --seed 0 --workers 1 --no-progress
    -o /tmp/pairtune2/pair-pi.yaml
  parallel: 1 local process(es)
  wall_s: 558.0
  convergence:
  - - 6
    - 1.115641155357184
  - - 12
    - 0.6263262667652264
  - - 18
    - 0.6236044502085292
  - - 24
    - 0.6236044502085292
  - - 30
    - 0.6171076958025848
  - - 36
    - 0.6036137076320297
  - - 42
    - 0.6036137076320297
  - - 48
    - 0.6001241832755646
  - - 54
    - 0.6001241832755646
  - - 60
    - 0.6001241832755646
