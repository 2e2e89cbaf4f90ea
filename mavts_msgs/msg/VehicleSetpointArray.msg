# All vehicles' setpoints of one control (feedback) tick.
# frame_id of header: {E}; stamp: time the tick was computed.
std_msgs/Header header

uint32 tick                                # feedback tick counter of the controller
builtin_interfaces/Time load_state_stamp   # stamp of the LoadState sample the tick was computed from (end-to-end latency)
VehicleSetpoint[] setpoints                # one per vehicle, ordered by vehicle_id
