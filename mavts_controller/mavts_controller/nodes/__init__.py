"""ROS 2 side of the controller package: the ``decision`` and ``controller`` nodes, message conversions and
the parameter plumbing (``ParamSpec``, ``run_nodes``) every MAVTS node uses."""
