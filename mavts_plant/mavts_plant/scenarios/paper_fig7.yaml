# The paper's simulation study (Section 5.1.1) with the tilt band of Fig. 7's caption,
# [acos 0.85, acos 0.7] from the vertical: 0.7 <= e3^T R0 e3 <= 0.85 (PAPER-NOTES 1). Everything
# else as paper.yaml. Decisions (docs/scenarios.md):
#  - the monitors check [0.7, 0.85]; the controller is built for [0.78, 0.85] (controller_tilt_cos):
#    at e3^T R0 e3 = 0.7 the load's tilt equals the joint range L_c = 0.7, so holding it still needs
#    every vehicle on its joint limit and no wrench set of Lemma 1 around that hover exists; 0.77 is
#    the lowest edge (steps of 0.01) with a wrench set, 0.78 keeps twice its torque radius;
#  - z4 of R0(0) read as a random yaw about e3 (PAPER-NOTES 5); goal as paper.yaml;
#  - d_i ~ U(-1, 1) on the vehicles read as both d_i,r of (2b) and d_i,t of (2a), per component (PAPER-NOTES 8).
name: paper_fig7
duration_s: 20.0
initial: {position_m: [2.0, 0.0, 10.0], rotation_vector_rad: [0.4, 0.4, 0.0]}
goal: {position_m: [0.0, 0.0, 0.0], rotation_vector_rad: [-0.4243, -0.4243, 0.0]}
obstacles:
  - {center_m: midpoint, radius_m: 1.5}   # halfway from the (randomised) start to the goal: p0(0)/2
constraints: {load_tilt_cos: [0.7, 0.85], controller_tilt_cos: [0.78, 0.85], joint_cos_min: 0.7,
              angular_rate_max_rad_s: 1.0}
disturbance: {vehicle_rad_s2: 1.0, load_m_s2: 1.0, load_rad_s2: 1.0, vehicle_m_s2: 1.0, redraw_period_s: 0.01}
randomize: {position_m: [1.0, 1.0, 1.0], yaw_rad: 3.14159}
tolerances: {position_m: 0.15, attitude_rad: 0.1, settle_window_s: 2.0}
