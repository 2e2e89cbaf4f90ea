# The paper's simulation study (Section 5.1.1). Decisions (docs/scenarios.md):
#  - tilt band [0.8, 0.85] of Sec. 5.1.1 (Fig. 7's caption says [0.7, 0.85]; PAPER-NOTES 1);
#  - z4 of R0(0) = exp(z4^) exp(0.4 (1,1,0)^) read as a random yaw about e3 (PAPER-NOTES 5);
#  - goal R = exp(-0.6 (1/sqrt2, 1/sqrt2, 0)^) = rotation vector (-0.4243, -0.4243, 0);
#  - d_i ~ U(-1, 1) on the vehicles read as both d_i,r of (2b) and d_i,t of (2a), per component (PAPER-NOTES 8).
name: paper
duration_s: 20.0
initial: {position_m: [2.0, 0.0, 10.0], rotation_vector_rad: [0.4, 0.4, 0.0]}
goal: {position_m: [0.0, 0.0, 0.0], rotation_vector_rad: [-0.4243, -0.4243, 0.0]}
obstacles:
  - {center_m: midpoint, radius_m: 1.5}   # halfway from the (randomised) start to the goal: p0(0)/2
constraints: {load_tilt_cos: [0.8, 0.85], joint_cos_min: 0.7, angular_rate_max_rad_s: 1.0}
disturbance: {vehicle_rad_s2: 1.0, load_m_s2: 1.0, load_rad_s2: 1.0, vehicle_m_s2: 1.0, redraw_period_s: 0.01}
randomize: {position_m: [1.0, 1.0, 1.0], yaw_rad: 3.14159}
tolerances: {position_m: 0.15, attitude_rad: 0.1, settle_window_s: 2.0}
