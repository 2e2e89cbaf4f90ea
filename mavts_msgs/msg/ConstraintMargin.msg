# Distance of one constraint from its bound; positive = satisfied.
string name        # e.g. obstacle_clearance, load_tilt, angular_rate, joint_range, thrust, input_force, input_torque
float64 margin     # signed margin in `unit`
string unit        # unit of margin, e.g. m, rad/s, N, 1 (cosine)
bool violated      # margin < 0
