# smactl twin: a plant model from identification data (sim/plant/twin.py)
thermal:
  h_per_s: 0.6251448757644997
  gamma_k_per_s_v2: 2.4390836899085033
  t_inf_c: 20.0
  lag_s: 0.0
  sleeve: null
hrnn_model: hrnn-default.json
tracker:
  latency_s: 0.02
  position_noise_m: 0.0014
  orientation_noise_deg: 0.1
  rate_hz: 100.0
  seed: 1
source: "smactl twin --from-sim: 3.4 V step (seed 0) on the simulated plant through\
  \ the daemon's cycle, h by heating-branch, \u03B3 by eq 26 with the simulated heating\
  \ curve; HRNN hrnn-default.json (simulated plant (config/plant.yaml), dt 0.02 s);\
  \ tracker noise of config/sim.yaml, latency 20 ms"
