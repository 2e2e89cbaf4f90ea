"""ROS 2 side of Swarmlink: the ``swarmlink`` node, the vehicle-side ``vehicle_bridge`` and both composed in
one process (``swarmlink_hil``), with their message conversions."""
