# Command for one vehicle's flight controller in one control tick (paper (45), (46)).
uint8 vehicle_id                  # 1..n, the vehicle's index in the airframe (Swarmlink node id)
geometry_msgs/Quaternion attitude # commanded attitude Rbar_i, body {O_i} w.r.t. {E} (unit quaternion)
geometry_msgs/Vector3 body_rate   # desired body rate omegabar_i for the inner loop (23) [rad/s, {O_i}]
float64 thrust_n                  # thrust magnitude T_i >= 0 [N], acting along -R_i e3
