"""ROS 2 nodes of the bring-up: the scripted ``operator`` and the MCAP ``recorder``."""
