# State of one vehicle as its flight controller reports it (plant output / Swarmlink uplink).
uint16 STATUS_ARMED=1            # motors armed
uint16 STATUS_FAILSAFE=2         # vehicle-side failsafe active (no valid fresh setpoint)
uint16 STATUS_THRUST_SATURATED=4 # commanded thrust clipped to T_m or rotor limits
uint16 STATUS_JOINT_LIMIT=8      # joint cone e3' R0' R_i e3 >= L_c violated
uint16 STATUS_SETPOINT_STALE=16  # last setpoint older than the freshness bound
uint16 STATUS_ESTOPPED=32        # emergency stop latched (motors off until disarmed)

uint8 vehicle_id                 # 1..n
geometry_msgs/Quaternion attitude  # R_i, body {O_i} w.r.t. {E}
geometry_msgs/Vector3 body_rate    # omega_i [rad/s, {O_i}]
float64 thrust_n                 # actual thrust magnitude T_i [N]
uint16 status                    # bitwise OR of STATUS_*
float64 adaptive_estimate        # b_a* of the adaptive law (26) [rad/s^2]
