# Link health of every Swarmlink node. frame_id of header: the CAN channel.
std_msgs/Header header
LinkHealth[] nodes      # one per vehicle, ordered by node_id
LinkHealth bus          # counters over every frame received on the bus (node_id 255), incl. unknown ids
