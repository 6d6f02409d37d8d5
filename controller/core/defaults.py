"""The paper's constants, named as in the paper: the one source of truth for them.

Hannen, Crews & Buckner (2012), "Indirect intelligent sliding mode control of a shape memory alloy
actuated flexible beam using hysteretic recurrent neural networks", Smart Mater. Struct. 21 085015.
Configs may override any of these; nothing else in the code repeats the numbers.
"""

from __future__ import annotations

# --- Temperature model, section 3.1 (eq 13) ---
H_PER_S = 0.637  # heat loss coefficient h, 1/s
GAMMA_K_PER_S_V2 = 2.47  # power coefficient γ, K/(s V²)
# Ambient temperature T∞ (not given by the paper; a lab's room temperature). The one default:
# ThermalModel, the simulated plant (sim/plant/params.py) and `smactl identify --t-inf-c` read it.
T_INF_C = 20.0

# --- IISMC gains, section 2.3 (eq 10) ---
K_SWITCH_V2 = 24.0  # switching gain k, in units of u = V²
PHI_K = 40.0  # boundary-layer thickness φ, in units of s (kelvin)
LAMBDA_P_PER_S = 0.0  # proportional gain λP of the equivalent term, 1/s
LAMBDA_I_PER_S = 3.0  # integral gain λI of the sliding surface, 1/s

# --- Observer, section 2.5 (eq 15) ---
# L = 2000 in K/s per unit of *normalised* HRNN angle (the project's reading; see observer.py).
L_OBSERVER = 2000.0

# --- PI baseline, section 3.3 ---
# kp, ki on the angle error in radians, output in volts (the project's reading; see pi.py).
KP_V_PER_RAD = 4.5
KI_V_PER_RAD_S = 10.0

# --- Loop, section 2.9 ---
CONTROL_HZ = 50.0

# --- HRNN grid, section 3.2 ---
HRNN_N_FORWARD = 151  # forward temperatures 0 … 1 in steps of 1/150 (the paper: 0.00667)
HRNN_N_REVERSE = 21  # reverse temperatures T_F − 0.0 … T_F − 1.0 in steps of 0.05
HRNN_REVERSE_STEP = 0.05

# --- Table 1: bending model ---
EI_N_M2 = 1.30e-4
TENDON_RADIUS_M = 0.0635e-3
OFFSET_A_M = 1.0e-3
ACTIVE_LENGTH_M = 88.0e-3
PRESTRAIN = 0.04

# --- Identification, section 2.7 ---
RAMP_RATE_V_PER_S = 0.0245  # 24.5 mV/s

# --- Table 2: hardware results (reference, freq) -> (IISMC err, PI err, IISMC V, PI V) ---
TABLE2: dict[tuple[str, float], tuple[float, float, float, float]] = {
    ("sine", 0.05): (0.37, 0.54, 2.55, 2.54),
    ("sine", 0.067): (0.55, 0.82, 2.62, 2.70),
    ("sine", 0.1): (0.99, 1.30, 2.84, 2.91),
    ("ramp", 0.05): (0.43, 0.70, 2.43, 2.68),
    ("ramp", 0.067): (0.61, 0.99, 2.55, 2.84),
    ("ramp", 0.1): (0.99, 1.49, 2.63, 2.91),
}

# Section 3.2: simulated HRNN costs (training, testing) after 65 epochs.
PAPER_HRNN_COST_SIM = (1.39e-4, 1.36e-4)
