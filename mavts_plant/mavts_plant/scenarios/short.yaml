# A short version of the paper scenario for fast closed-loop tests (8 s): the paper's goal, a start
# 1.2 m away with an attitude near the goal's (rotation vector (-0.45, -0.36, 0), tilt cos 0.839,
# inside the tube-MPC's tightened band), the paper's constraints and disturbances, and an obstacle
# beside the straight path. (The paper's own start attitude needs a half-turn of the tilt
# direction inside the band, which takes most of the paper's 20 s.)
name: short
duration_s: 8.0
initial: {position_m: [1.0, 0.0, 0.6], rotation_vector_rad: [-0.45, -0.36, 0.0]}
goal: {position_m: [0.0, 0.0, 0.0], rotation_vector_rad: [-0.4243, -0.4243, 0.0]}
obstacles:
  - {center_m: [0.5, 0.8, 0.3], radius_m: 0.3}
constraints: {load_tilt_cos: [0.8, 0.85], joint_cos_min: 0.7, angular_rate_max_rad_s: 1.0}
disturbance: {vehicle_rad_s2: 1.0, load_m_s2: 1.0, load_rad_s2: 1.0}
randomize: {position_m: [0.1, 0.1, 0.1], yaw_rad: 0.0}
tolerances: {position_m: 0.15, attitude_rad: 0.1, settle_window_s: 2.0}
