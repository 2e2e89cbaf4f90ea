"""Swarmlink: the one-to-many CAN protocol of MAVTS (ROS-free codec on python-can and cantools), the Swarmlink node and the vehicle-side bridge."""
