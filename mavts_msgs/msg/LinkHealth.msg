# Health of one Swarmlink node (vehicle or load computer) as seen by the receiver.
uint8 HEALTH_NOMINAL=0
uint8 HEALTH_ADVISORY=1
uint8 HEALTH_CAUTION=2
uint8 HEALTH_WARNING=3

uint8 node_id                    # Swarmlink node id (0 = load computer, 1..n = vehicles)
bool online                      # heard within the offline timeout (bus entry: the bus is open)
builtin_interfaces/Time last_seen  # receive time of the last valid frame
float64 uptime_s                 # uptime reported in the node's heartbeat [s]
uint8 health                     # HEALTH_* from the node's heartbeat
uint8 node_mode                  # mode reported in the heartbeat
uint32 frames_ok                 # valid frames received (decoded and applied)
uint32 frames_corrupt            # dropped: CRC mismatch or malformed payload
uint32 frames_out_of_range       # dropped: a decoded signal outside its range (e.g. thrust > T_m, non-unit quaternion)
uint32 frames_duplicate          # dropped: repeated counter
uint32 frames_out_of_order       # dropped: counter went backwards
uint32 frames_stale              # dropped: older than the freshness bound
uint32 frames_unknown_id         # dropped: CAN id not in the protocol
uint32 frames_wrong_length       # dropped: DLC does not match the frame kind
uint32 tx_errors                 # bus entry: frames the bus refused to send (full queue, bus down)
uint32 bus_reopens               # bus entry: times the bus was reopened after it went away
