# Reference handed from the Decision node to the Controller.
# frame_id of header: the world frame {E} (z down).
std_msgs/Header header

geometry_msgs/Pose target_pose    # position: desired system COM p0d [m, {E}]; orientation: desired load attitude R0d, {F_l} w.r.t. {E}
FlightMode mode                   # flight mode the reference belongs to
float64 vehicle_yaw_rad           # yaw reference psi of every vehicle's commanded attitude (46) [rad, about e3 of {E}]
uint32 sequence                   # increases each time the Decision node accepts a new goal
