# Simulated antagonistic pair (issue 16): two HEM SMA tendons on opposite sides of one beam.
# Equations: sim/plant/pair.py and docs/plant.md ("The antagonistic pair"); keys and checks:
# sim/plant/pair_params.py. Loaded and validated by sim.plant.pair_params.load_pair_params().
#
# tendon_a sits at +offset_a_m: heating A bends the beam to positive angles; tendon_b sits at
# -offset_a_m on the other side: heating B bends it to negative angles. Each tendon is a whole
# single-tendon plant (the keys of config/plant.yaml): its own thermal model, material, grid and
# pre-strain. Both cold at eps_p = eps_t: both just taut, the beam straight; bending towards one
# tendon stretches the other past its natural length (a cold tendon pulls back as a spring of
# modulus e_m_pa), which is the antagonist's pre-strain.
#
# Shared keys (one beam, one integrator, one tracker) must be equal in both tendons, or the file
# is rejected naming tendon_b.<key>: ei_nm2, length_m, dt_s, noise.
#
# tendon_b is tendon_a (a YAML merge: a symmetric pair); to make the pair asymmetric, write the
# key that differs under tendon_b after the merge line (a nested section such as sleeve: must
# then be written whole, a merge is shallow).

tendon_a: &tendon
  thermal_model: single
  wire: 0.127mm             # 0.127mm (paper) | 0.25mm | 0.38mm: slower by Flexinol cooling times
  h_per_s: 0.637            # heat-loss coefficient h, 1/s (paper 3.1), as identified
  gamma_k_per_s_v2: 2.47    # power coefficient gamma, K/(s V^2) (paper 3.1), as identified
  sleeve:                   # used with thermal_model: sleeve (the paper gives no tube size)
    tube_id_m: 0.30e-3      # bore of a typical small PTFE tube for a 0.127 mm wire
    tube_od_m: 0.76e-3      # outside diameter
    lag_scale: 1.0          # x tube heat capacity for lag studies (0 = massless = single node)
    outer_film_w_per_m2_k: null  # null: outer loss calibrated so identification returns h, gamma;
                            # a number (still air ~30-45): physical loss, h follows (42: h ~0.15)
  t_inf_c: 20.0             # ambient temperature, degC
  latent_heat_k: 0.0        # Lh/c, K per full transformation (0 = off as in the paper; ~29 if on)

  # --- tendon material, HEM kernels ---
  e_a_pa: 60.0e+9           # austenite modulus E_A
  e_m_pa: 30.0e+9           # martensite modulus E_M
  eps_t: 0.04               # transformation strain
  eps_p: 0.04               # pre-strain (Table 1)
  c_t_pa_per_k: 7.0e+6      # Clausius-Clapeyron slope C_T
  t_t_c: 50.0               # loop centre at zero stress
  sigma_r_median_pa: 45.0e+6  # median loop half-width
  c_r: 0.2                  # log-normal shape of sigma_R
  s_i_pa: 15.0e+6           # std of the interaction stress
  kernel_volume_m3: 5.0e-23
  tau_s: 0.02               # relaxation time
  phases: 2                 # 2: M+/A kernels (default); 3: M+/A/M- (leaves residual M- on cooling)

  # --- homogenisation grid (24 x 12 = 288 kernels) ---
  n_sigma_i: 24
  sigma_i_span: 3.5         # sigma_I points over +-3.5 s_I
  n_sigma_r: 12
  sigma_r_span: 3.0         # sigma_R = median * exp(c_R u), u over +-3

  # --- beam, Table 1 ---
  ei_nm2: 1.30e-4
  tendon_radius_m: 0.0635e-3
  offset_a_m: 1.0e-3
  length_m: 88.0e-3

  # --- integration and supply ---
  dt_s: 0.005               # internal step; the 50 Hz loop's 20 ms is split into 4 sub-steps
  supply_volts: 5.0         # bench supply switched by PWM: V_equiv^2 = duty * Vs^2

  # --- initial state: cold, straight beam ---
  initial_temp_c: null      # null: start at t_inf_c
  initial_x_plus: 1.0

  # --- measured-angle noise (tracker view), seeded ---
  noise:
    seed: 0
    angle_sigma_deg: 0.05
    dropout_prob: 0.0
    outlier_prob: 0.0
    outlier_sigma_deg: 5.0

tendon_b:
  <<: *tendon
