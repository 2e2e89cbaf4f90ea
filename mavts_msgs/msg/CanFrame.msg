# One raw CAN frame, for debugging (can_msgs is not available on every platform).
std_msgs/Header header   # stamp: time the frame was sent or received; frame_id: CAN channel name
uint32 id                # arbitration id (11 or 29 bit)
bool is_extended         # 29-bit id
bool is_remote           # remote transmission request
bool is_error            # error frame
bool is_fd               # CAN FD frame
bool is_rx               # true: received; false: transmitted by this node
uint8 dlc                # data length code
uint8[] data             # payload bytes (0..8, up to 64 for FD)
