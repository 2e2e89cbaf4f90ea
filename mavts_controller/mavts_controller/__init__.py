"""MAVTS control core: the paper's hierarchical tube-based MPC, free of ROS.

Top level: the model (``airframe``, ``state``, ``so3``), the sets (``wrench_set``,
``tube``, ``lipschitz``), the laws (``feedback``, ``terminal``, ``allocation``,
``attitude_control``, ``baseline``, ``decision``) and Algorithm 1 as one object
(``algorithm.TubeMpcController``). ``mpc/`` is the nominal NMPC (42);
``nodes/`` the Decision and Controller nodes (the only modules here that import
rclpy or mavts_msgs); ``tools/`` the benchmark and the model report.
"""
