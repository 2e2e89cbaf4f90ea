# prototype_3quad: the three-quadrotor prototype of the paper (Fig. 2, sec. 5.3),
# geometry and load ours (not in the paper); vehicles as in Table 2.
name: prototype_3quad
gravity_m_s2: 9.81
vehicle:
  mass_kg: 1.121
  inertia_diag_kg_m2: [0.01, 0.0082, 0.0148]
  thrust_weight_ratio: 3.0
  rotor_thrust_coeff_N_s2_rad2: 1.2953e-5
  rotor_drag_coeff_Nm_s2_rad2: 1.0368e-7
  arm_length_m: 0.2
  actuator_time_constant_s: 0.041
  actuator_delay_s: 0.0015
vehicle_positions_m:                    # ours: equilateral triangle, circumradius 0.4 m
  - [0.4, 0.0, 0.0]
  - [-0.2, 0.34641016151377546, 0.0]
  - [-0.2, -0.34641016151377546, 0.0]
load:                                   # ours: 2 kg plate 0.8 m x 0.8 m x 0.02 m
  mass_kg: 2.0
  shape: box
  dimensions_m: [0.8, 0.8, 0.02]
joint_cos_min: 0.7
limits:
  tilt_cos_min: 0.8
  tilt_cos_max: 0.85
  omega_max_rad_s: 1.0
wrench_set:
  hover_tilt_cos_min: 0.8
  hover_tilt_cos_max: 0.85
  force_margin_N: 4.0
  centre: hover_band
tightening:
  force_cap_N: 2.0
  torque_cap_fraction: 0.5
  tilt_margin_fraction: 0.1
gains:
  k1: 1.5                               # ours: load loops slow enough for the inner loop + actuator lag (docs 4)
  k2: 3.5
  k3: 70.0
  k4: 37.0
  k6: 1.0
  k7: 2.0
  k8: 0.8
  k9: 1.6
  h11: 1.0
  h21: 1.0
  h22: 1.0
  q11: 0.5
  q12: 0.5
  q21: 0.1
  q22: 0.1
  r1: 0.001
  r2: 0.0001
attitude_gains:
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
    tilt_margin: 0.01                   # nominal band = [a + 0.01, b - 0.01]: D3 of docs/nmpc.md
