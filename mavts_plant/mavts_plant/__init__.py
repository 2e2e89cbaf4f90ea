"""Simulated MAVTS plant (load + quadrotors, ROS-free core), offline simulator and the plant node."""
