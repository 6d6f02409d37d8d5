# Gains tuned at 20 ms of tracker latency (issue 18, item 7): the PI and the IISMC (options
# all) tuned alike on a twin with a 20 ms tracker latency (smactl twin --from-sim
# --latency-ms 20), budget 60, seed 0. Score them: smactl reproduce --tuned
# config/tuned-gains-20ms.yaml --seeds 5 --tracker-latency-ms 20 (docs/results.md).
controller:
  kind: pi
  pi:
    kp: 72.92339877805186
    ki: 36.4977780385798
tuning:
  score: 0.37251309691523166
  evaluations: 56
  budget: 60
  seed: 0
  base_gains:
    pi.kp: 4.5
    pi.ki: 10.0
  date: '2026-12-24T20:37:21Z'
  search: differential evolution, population 8
  twin: config/twin-sim-20ms.yaml
  command: smactl tune --controller pi --twin config/twin-sim-20ms.yaml --budget 60
    --seed 0 --workers 1 --no-progress -o pi20.yaml
  penalty_volts: 0.0
  penalty_chatter: 0.0
  parallel: 1 local process(es)
  options: paper
  score_definition: mean RMS error (deg) over Table 2's six references, second period,
    on the twin (+ penalties)
  wall_s: 855.9
  convergence:
  - - 8
    - 0.43063398486509513
  - - 16
    - 0.43063398486509513
  - - 24
    - 0.37251309691523166
  - - 32
    - 0.37251309691523166
  - - 40
    - 0.37251309691523166
  - - 48
    - 0.37251309691523166
  - - 56
    - 0.37251309691523166
---
controller:
  kind: iismc
  smc:
    tr_dot_tau_s: 0.04
    k_switch: 75.80037339661676
    phi: 2.3550394610789147
    lambda_p: 8.621659490005564
    lambda_i: 0.250048199130827
  iismc:
    ref_ki_per_s: 8.0
    ref_correction_max_deg: 10.0
    estimate_thermal: true
    soft_start_deg_per_s: 20.0
    soft_start_k_per_s: 10.0
  observer_l: 72.61395540518208
tuning:
  score: 0.12824276990684966
  evaluations: 60
  budget: 60
  seed: 0
  base_gains:
    smc.k_switch: 24.0
    smc.phi: 40.0
    smc.lambda_p: 0.0
    smc.lambda_i: 3.0
    observer_l: 2000.0
  date: '2026-12-24T20:56:18Z'
  search: differential evolution, population 20
  twin: config/twin-sim-20ms.yaml
  command: smactl tune --controller iismc --options all --twin config/twin-sim-20ms.yaml
    --budget 60 --seed 0 --workers 1 --no-progress -o iismc20.yaml
  penalty_volts: 0.0
  penalty_chatter: 0.0
  parallel: 1 local process(es)
  options: all
  score_definition: mean RMS error (deg) over Table 2's six references, second period,
    on the twin (+ penalties)
  wall_s: 1134.9
  convergence:
  - - 20
    - 0.12962634298440404
  - - 40
    - 0.12824276990684966
  - - 60
    - 0.12824276990684966
