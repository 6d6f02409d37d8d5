# smactl daemon config for the simulated antagonistic pair (two tendons, two PWM channels):
# `smactl sim --config config/sim-pair.yaml` in one shell, `smactl run --config
# config/sim-pair.yaml` in another. As config/sim.yaml, with a pair controller, a bidirectional
# reference, the safety range both ways and the pair plant (config/plant-pair.yaml); its own pty
# and tracker port, so it can run beside the single-tendon bench.

controller:
  kind: pair-iismc               # pair-iismc | pair-pi (two channels: A on pin 9, B on pin 10)
  hrnn_model: hrnn-pair-a.json   # tendon A's HRNN (smactl train --sim --pair-tendon a)
  v_max_volts: 4.0               # per tendon
  # The tuned pair (config/tuned-gains-pair.yaml: both controllers tuned alike on three tuning
  # plants, never this one; docs/control.md, "bidirectional Table 2, tuned vs tuned"). The
  # untuned law is one step away: delete observer_l and smc (their defaults are the paper's
  # gains) and set bias_temp_c 49 and pair_pi {kp: 45, ki: 15, bias_volts: 0}.
  observer_l: 1405.790467778218
  smc: {k_switch: 55.3975981928613, phi: 32.95474095756785, lambda_p: 50.0,
        lambda_i: 8.533773766390723}
  pair_iismc:
    hrnn_model_b: hrnn-pair-b.json
    bias_temp_c: 49.656128902139784  # the idle tendon's co-contraction bias (20 = t_inf: none)
    assist: 1.0
  pair_pi: {kp: 3459.037887021589, ki: 1595.0919040549475, bias_volts: 0.6631379143000818}

reference:
  kind: sine                     # sine | ramp | step | constant | csv
  freq_hz: 0.05
  low_deg: -20.0                 # positive bends towards tendon A, negative towards B
  high_deg: 20.0
  duration_s: 0                  # 0: run until SIGTERM / Ctrl-C

loop:
  rate_hz: 50
  gc_freeze: true

tracker:
  kind: igtl                     # OpenIGTLink TRANSFORMs (PLUS Server, or smactl sim)
  host: 127.0.0.1
  port: 18945
  base_device: BaseToTracker
  tip_device: TipToTracker
  max_age_s: 0.1
  geometry:
    tangent_axis: [1.0, 0.0, 0.0]
    tip_tangent_axis: [1.0, 0.0, 0.0]
    normal_axis: [0.0, 0.0, 1.0]   # signed angle about the bending-plane normal
    length_m: 0.088

mcu:
  port: /tmp/smactl-sim-pair/mcu # the simulator makes this symlink to its pty
  baud: 250000                  # protocol v2 default: exact at 16 MHz (115200 is +2.1 % off)
  reply_timeout_s: 0.004        # wait per try; up to 3 tries within 12 ms
  command_timeout_ms: 200
  supply_volts: 5.0              # must match the plant's supply (config/plant-pair.yaml)

safety:
  max_stale_cycles: 3
  angle_min_deg: -40.0           # the pair bends both ways (the shipped pair reaches ~+-30 deg)
  angle_max_deg: 40.0
  max_jump_deg: 10.0
  temp_obs_max_c: 110.0
  v_max_volts: 4.5
  cocontraction_max_volts: 3.0   # never both tendons above 3 V (the bias holds ~2.7 V)
  rearm: auto                    # auto | manual (SIGUSR1)
  rearm_clear_cycles: 25

log:
  # Relative to this file's folder in a copy (`smactl init DIR`: DIR/logs). Read as the shipped
  # default (from the installed package or the checkout's config/), a relative folder means
  # $SMACTL_LOG_DIR or else ./logs in the current directory: never inside the package.
  folder: logs
  flush_period_s: 1.0

live:                            # Foxglove WebSocket view of the run (config/foxglove-layout.json)
  enabled: false
  host: 127.0.0.1                # read-only telemetry; another host exposes it to the network
  port: 8766                     # WebSocket subprotocol foxglove.sdk.v1 only (current Foxglove)

sim:
  plant: plant-pair.yaml
  step_s: 0.004
  tracker_rate_hz: 100
  position_noise_m: 1.4e-3       # trakSTAR static position accuracy (RMS)
  orientation_noise_deg: 0.1
  seed: 0
  mcu: virtual                   # virtual | simavr
