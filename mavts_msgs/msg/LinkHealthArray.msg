# Link health of every Swarmlink node. frame_id of header: empty.
std_msgs/Header header
LinkHealth[] nodes
