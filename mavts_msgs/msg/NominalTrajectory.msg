# Nominal trajectory of the NMPC (42) solved at t_k, with its tube.
# frame_id of header: {E}; stamp: t_k. Element j is the nominal at t_k + j * sample_time_s.
std_msgs/Header header

float64 sample_time_s                    # delta_t of the NMPC [s]
geometry_msgs/Pose[] poses               # pbar0 [m, {E}] and Rbar0 ({F_l} w.r.t. {E})
geometry_msgs/Vector3[] linear_velocities   # vbar0 [m/s, {E}]
geometry_msgs/Vector3[] angular_velocities  # omegabar0 [rad/s, {F_l}]
geometry_msgs/Wrench[] wrenches          # nominal input (Fbar0 [N], taubar0 [N m]) in {F_c}; one fewer than poses
TubeRadii tube                           # tube radii valid along the whole trajectory
