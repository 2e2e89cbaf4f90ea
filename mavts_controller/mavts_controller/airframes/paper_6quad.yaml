# paper_6quad: the simulation airframe of the paper (Table 2, sec. 5.1).
# Units SI, frames as in the paper: {E} z down, {F_l} at the load COM.
# Values not in the paper are marked "ours" (see mavts_controller/docs/model_and_sets.md).
name: paper_6quad
gravity_m_s2: 9.81
vehicle:
  mass_kg: 1.121                        # Table 2
  inertia_diag_kg_m2: [0.01, 0.0082, 0.0148]   # Table 2
  thrust_weight_ratio: 3.0              # T_m = 3 m_i g (paper: "L2 m_i g", L2 = 3)
  rotor_thrust_coeff_N_s2_rad2: 1.2953e-5      # Table 2
  rotor_drag_coeff_Nm_s2_rad2: 1.0368e-7       # Table 2
  arm_length_m: 0.2                     # ours (not in the paper)
  actuator_time_constant_s: 0.041       # T_a, sec. 5.1.1 (12-inch rotor of [40])
  actuator_delay_s: 0.0015              # tau_a, sec. 5.1.1
vehicle_positions_m:                    # w_i in {F_l}, Table 2
  - [0.35, 0.0, 0.0]
  - [0.35, -0.45, 0.0]
  - [-0.35, -0.45, 0.0]
  - [-0.35, 0.0, 0.0]
  - [-0.35, 0.45, 0.0]
  - [0.35, 0.45, 0.0]
load:                                   # ours: 5 kg (Table 2) aluminium-like plate covering the six joints
  mass_kg: 5.0
  shape: box
  dimensions_m: [0.9, 1.1, 0.02]
joint_cos_min: 0.7                      # L_c: e3^T R0^T R_i e3 >= 0.7 (sec. 5.1.1)
limits:
  tilt_cos_min: 0.8                     # 0.8 <= e3^T R0 e3 <= 0.85 (sec. 5.1.1; Fig. 7 says 0.7)
  tilt_cos_max: 0.85
  omega_max_rad_s: 1.0                  # ||omega0|| < 1 rad/s
wrench_set:                             # which member of Lemma 1's family (wrench_set.py)
  hover_tilt_cos_min: 0.8               # contain the hover wrench over the whole tilt band
  hover_tilt_cos_max: 0.85
  force_margin_N: 8.0                   # room around every hover force
  centre: hover_band
tightening:                             # ours: caps on (43)-(44) when the tube does not fit (docs)
  force_cap_N: 4.0
  torque_cap_fraction: 0.5
  tilt_margin_fraction: 0.1
gains:                                  # ours; Prop. 2 conditions checked in tube.py
  k1: 1.5                               # ours: load loops slow enough for the inner loop + actuator lag (docs 4)
  k2: 12.0
  k3: 150.0
  k4: 80.0
  k6: 1.0
  k7: 2.0
  k8: 0.3                               # ours: terminal v_d = -k8 p_e slow enough to brake inside U_w (k8 = 0.8 overshoots the goal by 1.65 m)
  k9: 1.6
  h11: 1.0
  h21: 1.0
  h22: 1.0
  q11: 0.5
  q12: 0.5
  q21: 0.1
  q22: 0.1
  r1: 0.02                               # torque weight: smooth nominal tilt manoeuvres the lagging vehicles can follow (D3b)
  r2: 0.0001
attitude_gains:                         # ours; inner loop (22)-(26)
  k_i1: 10.0
  k_i2: 40.0
  eps: 0.05
  eps1: 0.05
  kappa1: 0.05
  gamma1: 0.1
disturbance_bounds:                     # EFFECTIVE bounds used by the tube (docs/model_and_sets.md 4):
  # U(-1, 1) per component held h = 10 ms, averaged over the loop time constant T:
  # b = 4 sqrt(h/T) (4 sigma of the window mean, times sqrt(3)); worst case would be sqrt(3).
  b_0t_m_s2: 0.75                       # T = 0.28 s (position loop)
  b_0r_rad_s2: 0.5                      # T = 0.67 s (attitude loop, 1/k1)
  b_a_rad_s2: 1.7320508075688772        # vehicles: worst case, used by Prop. 1 only
  attitude_tracking_delta_R: 0.005      # effective ||(R_i - R_bar_i) e3|| (Lemma 3); campaign checks it
mpc:                                    # NMPC settings (docs/nmpc.md)
  horizon_s: 0.7                        # paper: prediction horizon 0.7 s
  sample_s: 0.1                         # paper: sampling time 0.1 s
  weights:                              # cost weights = gains q/r/h (Props. 3-4) unless set here
    slack_quadratic: 100.0              # soft state constraints: 1/2 rho2 s^2 + rho1 s
    slack_linear: 1000.0
  options:                              # MpcConfig fields (nmpc_types.py)
    solver: sqp_hpipm                   # Gauss-Newton SQP / RTI + HPIPM; "ipopt" = slow reference solver
    codegen: true                       # compile QP data to C, cached in $MAVTS_CACHE_DIR (no gcc: uncompiled)
    sqp_iterations: 1                   # 1 = real-time iteration; mpc.configure.CONVERGED_OPTIONS: converged SQP (docs/nmpc.md D6)
    first_solve_iterations: 20
    qp_tolerance: 1.0e-4
    tilt_margin: 0.02                   # nominal band = [a + 0.02, b - 0.02] = [0.82, 0.83]: D3 of docs/nmpc.md
    tilt_entry_s: 1.0                   # a start outside that band: the band shifted to it, sliding back in 1 s (D3b)
    tilt_entry_edges: both              # both edges of that band move ("near": only the start's side widens; D3b)
