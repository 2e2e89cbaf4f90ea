"""ROS 2 side of the plant package: the ``plant`` node."""
