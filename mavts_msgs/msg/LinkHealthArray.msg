# Link health of every Swarmlink node. frame_id of header: the CAN channel.
std_msgs/Header header
LinkHealth[] nodes      # one per vehicle, ordered by node_id
LinkHealth bus          # counters over every frame received on the bus (node_id 255), incl. unknown ids
float64 setpoint_age_s  # since the controller's last setpoint tick went on the bus [s]; -1 before the first
bool setpoints_stale    # no setpoint tick from the controller for longer than the vehicles' setpoint timeout (50 ms)
uint32 setpoint_outages # times the controller's setpoints went stale since start
