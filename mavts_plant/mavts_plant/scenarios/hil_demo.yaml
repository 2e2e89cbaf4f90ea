# HIL demo: the three-quadrotor prototype rests on the ground at the
# start (ground support in the plant), takes off 2 m (Decision), flies to a goal
# 3.3 m away and 1 m higher past an obstacle on the straight path, then lands
# back on its ground pose. The load stays near level: the paper's band
# 0.8..0.85 belongs to its six-vehicle study, and resting level on the ground
# needs e3'R0e3 = 1 inside the band. z is DOWN: z = -3 is 3 m up.
name: hil_demo
duration_s: 40.0
initial: {position_m: [0.0, 0.0, 0.0], rotation_vector_rad: [0.0, 0.0, 0.0]}
goal: {position_m: [3.0, 1.0, -3.0], rotation_vector_rad: [0.1, 0.0, 0.0]}
obstacles:
  - {center_m: [1.5, 0.5, -2.5], radius_m: 0.4}   # on the straight path from the take-off pose
constraints: {load_tilt_cos: [0.95, 1.0], joint_cos_min: 0.7, angular_rate_max_rad_s: 1.0}
disturbance: {vehicle_rad_s2: 0.5, load_m_s2: 0.5, load_rad_s2: 0.5}
randomize: {position_m: [0.0, 0.0, 0.0], yaw_rad: 0.0}
tolerances: {position_m: 0.15, attitude_rad: 0.1, settle_window_s: 2.0}
