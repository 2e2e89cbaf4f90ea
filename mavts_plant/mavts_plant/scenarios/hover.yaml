# Hold the goal pose under the paper's disturbances (start = goal); a smoke test of the loop.
name: hover
duration_s: 5.0
initial: {position_m: [0.0, 0.0, 0.0], rotation_vector_rad: [-0.4243, -0.4243, 0.0]}
goal: {position_m: [0.0, 0.0, 0.0], rotation_vector_rad: [-0.4243, -0.4243, 0.0]}
obstacles: []
constraints: {load_tilt_cos: [0.8, 0.85], joint_cos_min: 0.7, angular_rate_max_rad_s: 1.0}
disturbance: {vehicle_rad_s2: 1.0, load_m_s2: 1.0, load_rad_s2: 1.0}
randomize: {position_m: [0.0, 0.0, 0.0], yaw_rad: 0.0}
tolerances: {position_m: 0.15, attitude_rad: 0.1, settle_window_s: 2.0}
