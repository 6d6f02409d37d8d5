# smactl daemon config for the simulated bench: `smactl sim --config config/sim.yaml` in one
# shell, `smactl run --config config/sim.yaml` in another. Both read this file, so the pty path
# and the tracker port always agree. Relative paths resolve against this file's folder.
# Every key is validated: an unknown key, a wrong type or an out-of-range value is an error
# naming this file and the key. Defaults and units: controller/daemon_config.py.

controller:
  kind: iismc                    # iismc | pi
  hrnn_model: hrnn-default.json  # trained HRNN (smactl train), next to this file
  v_max_volts: 4.0
  # The ensemble-tuned IISMC, the winner on plants its tuning never saw (config/tuned-gains-
  # ensemble.yaml, tuning seed 0; docs/tuning.md, "Ensemble results"). The paper's law is one
  # option away: `scripts/demo --paper`, or delete observer_l, smc and iismc below (their
  # defaults are the paper's gains, options off).
  observer_l: 226.11356803403794
  smc: {k_switch: 22.96383840459696, phi: 3.8487720972839705, lambda_p: 8.861129745535527,
        lambda_i: 0.3920776406563686, tr_dot_tau_s: 0.04}
  iismc: {ref_ki_per_s: 8.0, ref_correction_max_deg: 10.0, estimate_thermal: true,
          soft_start_deg_per_s: 20.0, soft_start_k_per_s: 10.0}

reference:
  kind: sine                     # sine | ramp | step | constant | csv
  freq_hz: 0.1
  low_deg: 5.0
  high_deg: 25.0
  duration_s: 0                  # 0: run until SIGTERM / Ctrl-C
  start_within_deg: 1.0          # hold the start (15 deg) until the cold beam is there (0: off)

loop:
  rate_hz: 50
  gc_freeze: true

tracker:
  kind: igtl                     # OpenIGTLink TRANSFORMs (PLUS Server, or smactl sim)
  host: 127.0.0.1
  port: 18944
  base_device: BaseToTracker
  tip_device: TipToTracker
  max_age_s: 0.1
  geometry:
    tangent_axis: [1.0, 0.0, 0.0]
    tip_tangent_axis: [1.0, 0.0, 0.0]
    normal_axis: [0.0, 0.0, 1.0]   # signed angle about the bending-plane normal
    length_m: 0.088

mcu:
  port: /tmp/smactl-sim/mcu      # the simulator makes this symlink to its pty
  baud: 250000                  # protocol v2 default: exact at 16 MHz (115200 is +2.1 % off)
  reply_timeout_s: 0.004        # wait per try; up to 3 tries within 12 ms
  command_timeout_ms: 200
  supply_volts: 5.0              # must match the plant's supply (config/plant.yaml)

safety:
  max_stale_cycles: 3
  angle_min_deg: -10.0
  # 80: the paper's HRNN excitations (identify excite, train --sim) bend the simulated beam to
  # about 70 deg; with the bench's 60 the supervisor cut them short and the HRNN trained on
  # the interventions (test RMS 4.1 deg). On hardware, commission caps the excitation instead.
  angle_max_deg: 80.0
  max_jump_deg: 10.0
  temp_obs_max_c: 110.0
  v_max_volts: 4.5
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
  port: 8765                     # WebSocket subprotocol foxglove.sdk.v1 only (current Foxglove)

sim:
  plant: plant.yaml
  step_s: 0.004
  tracker_rate_hz: 100
  position_noise_m: 1.4e-3       # trakSTAR static position accuracy (RMS)
  orientation_noise_deg: 0.1
  seed: 0
  mcu: virtual                   # virtual | simavr
