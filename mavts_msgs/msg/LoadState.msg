# Measured state of the load, as the load's sensors report it (paper (6), (10)).
# frame_id of header: the world frame {E} (NED-like, z DOWN, gravity along +e3).
std_msgs/Header header

geometry_msgs/Pose pose                  # position: system COM p0 [m, {E}]; orientation: R0, {F_l} w.r.t. {E} (unit quaternion)
geometry_msgs/Vector3 linear_velocity    # v0, velocity of the system COM [m/s, {E}]
geometry_msgs/Vector3 angular_velocity   # omega0, angular velocity of the load [rad/s, {F_l}]
geometry_msgs/Point load_com_position    # position of the load's own COM (origin of {F_l}) [m, {E}]
