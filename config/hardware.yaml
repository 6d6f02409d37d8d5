# smactl daemon config for the lab bench: Arduino Uno driving the tendon's MOSFET, trakSTAR
# served by PLUS Server as OpenIGTLink TRANSFORMs. Install as /etc/smactl/smactl.yaml for the
# systemd unit (config/smactl.service). Relative paths resolve against this file's folder.

controller:
  kind: iismc
  hrnn_model: hrnn-default.json  # copy the trained model next to this file
  v_max_volts: 4.0
  # The tendon's temperature model, eq 13: dT/dt = -h (T - T_inf) + gamma V^2. These are the
  # paper's values (section 3.1) with a 20 degC room: REPLACE them with this beam's, identified
  # by `smactl commission --config THIS_FILE` (or `smactl identify step --pair ...`), and train
  # the HRNN with the same values (`smactl train LOGS --thermal h,gamma,t_inf`): the controller
  # and the HRNN must share one temperature scale.
  thermal:
    h_per_s: 0.637               # heat loss h, 1/s
    gamma_k_per_s_v2: 2.47       # power coefficient gamma, K/(s V^2)
    t_inf_c: 20.0                # room temperature T_inf, degC (thermometer)

reference:
  kind: sine
  freq_hz: 0.1
  low_deg: 5.0
  high_deg: 25.0
  duration_s: 0

loop:
  rate_hz: 50
  gc_freeze: true
  spin_s: 0.0

tracker:
  kind: igtl
  host: 127.0.0.1                # PLUS Server (PlusServer --config-file=...)
  port: 18944
  base_device: BaseToTracker     # PLUS transform names: <Tool>To<Reference>
  tip_device: TipToTracker
  max_age_s: 0.1
  position_scale: 0.001          # PLUS sends millimetres
  connect_timeout_s: 10.0
  geometry:
    tangent_axis: [1.0, 0.0, 0.0]    # trakSTAR sensor +x along the beam
    tip_tangent_axis: [1.0, 0.0, 0.0]
    normal_axis: [0.0, 0.0, 1.0]     # measure on the bench: the sensor axis normal to the bend
    length_m: 0.088

mcu:
  port: /dev/smactl-mcu          # udev SYMLINK from config/99-smactl.rules, or
                                 # /dev/serial/by-id/usb-Arduino__www.arduino.cc__0043_XXXXXXXX-if00
  baud: 250000                  # protocol v2 default: exact at 16 MHz (115200 is +2.1 % off)
  reply_timeout_s: 0.004        # wait per try; up to 3 tries within 12 ms
  connect_timeout_s: 5.0         # includes the Uno's bootloader reset
  command_timeout_ms: 200        # the MCU zeroes its output if the host goes silent this long
  supply_volts: 5.0              # the bench supply switched by the PWM MOSFET
  board_id: null                # the board id the daemon logs at start-up (e.g. 0x1a2b3c4d): pin it
                                 # here and no other board that answers on the port is armed

safety:
  max_stale_cycles: 3
  angle_min_deg: -10.0
  angle_max_deg: 60.0
  max_jump_deg: 10.0
  temp_obs_max_c: 110.0
  v_max_volts: 4.5
  rearm: manual                  # on the bench a person re-arms: systemctl kill -s USR1 smactl
  rearm_clear_cycles: 50

log:
  folder: /var/lib/smactl/logs   # StateDirectory=smactl in the unit
  flush_period_s: 1.0
  fsync_period_s: 5.0

live:                            # Foxglove WebSocket view of the run (config/foxglove-layout.json)
  enabled: false
  host: 127.0.0.1                # read-only telemetry; another host exposes it to the network
  port: 8765                     # WebSocket subprotocol foxglove.sdk.v1 only (current Foxglove)
