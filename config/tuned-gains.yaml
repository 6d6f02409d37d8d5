# Tuned gains for smactl reproduce --tuned: two documents, each as 'smactl tune -o' wrote it
# (same twin config/twin-sim.yaml, same budget 60, seed 0; merge one document's controller:
# section into a daemon config to run it). The IISMC was tuned with its options on
# (--options all: reference correction, h/γ estimation, soft start, Tr-rate filter), which
# scored better than the paper's law tuned the same way on the nominal and on both perturbed
# plants (docs/tuning.md); the paper-law result is kept there.
controller:
  kind: pi
  pi:
    kp: 225.2655444210379
    ki: 74.10602716756998
tuning:
  score: 0.18908645013844425
  evaluations: 56
  budget: 60
  seed: 0
  base_gains:
    pi.kp: 4.5
    pi.ki: 10.0
  date: '2026-12-16T05:00:54Z'
  twin: config/twin-sim.yaml
  command: smactl tune --controller pi --twin config/twin-sim.yaml --budget 60 --seed
    0 -o /tmp/tune2/pi.yaml
  penalty_volts: 0.0
  penalty_chatter: 0.0
  parallel: 2 local process(es)
  score_definition: mean RMS error (deg) over Table 2's six references, second period,
    on the twin (+ penalties)
  wall_s: 272.8
---
controller:
  kind: iismc
  smc:
    tr_dot_tau_s: 0.04
    k_switch: 163.10104108786558
    phi: 8.308481412117498
    lambda_p: 8.11052849575072
    lambda_i: 0.32760118385648873
  iismc:
    ref_ki_per_s: 8.0
    ref_correction_max_deg: 10.0
    estimate_thermal: true
    soft_start_deg_per_s: 20.0
    soft_start_k_per_s: 10.0
  observer_l: 247.22234542087912
tuning:
  score: 0.09737498568223986
  evaluations: 60
  budget: 60
  seed: 0
  base_gains:
    smc.k_switch: 24.0
    smc.phi: 40.0
    smc.lambda_p: 0.0
    smc.lambda_i: 3.0
    observer_l: 2000.0
  date: '2026-12-16T06:21:20Z'
  twin: config/twin-sim.yaml
  command: smactl tune --controller iismc --options all --twin config/twin-sim.yaml
    --budget 60 --seed 0 -o iismc.yaml
  penalty_volts: 0.0
  penalty_chatter: 0.0
  parallel: 2 local process(es)
  options: all
  score_definition: mean RMS error (deg) over Table 2's six references, second period,
    on the twin (+ penalties)
  wall_s: 416.8
