"""Control core (hierarchical tube-based MPC, ROS-free) and the Decision and Controller nodes of MAVTS."""
