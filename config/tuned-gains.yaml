# Tuned gains for smactl reproduce --tuned: two documents, each as 'smactl tune -o' wrote it
# (same twin config/twin-sim.yaml, same budget 60, seed 0; merge one document's controller:
# section into a daemon config to run it).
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
    k_switch: 109.61530095817838
    phi: 9.557640068980632
    lambda_p: 1.342058340168455
    lambda_i: 22.679963527330706
  observer_l: 523.9958898738146
tuning:
  score: 0.09998006387113362
  evaluations: 60
  budget: 60
  seed: 0
  base_gains:
    smc.k_switch: 24.0
    smc.phi: 40.0
    smc.lambda_p: 0.0
    smc.lambda_i: 3.0
    observer_l: 2000.0
  date: '2026-12-16T05:07:30Z'
  twin: config/twin-sim.yaml
  command: smactl tune --controller iismc --twin config/twin-sim.yaml --budget 60
    --seed 0 -o /tmp/tune2/iismc.yaml
  penalty_volts: 0.0
  penalty_chatter: 0.0
  parallel: 2 local process(es)
  score_definition: mean RMS error (deg) over Table 2's six references, second period,
    on the twin (+ penalties)
  wall_s: 394.4
