"""Swarmlink, the one-to-many CAN protocol of MAVTS, free of ROS: frame layouts, codec, integrity, both
endpoints (``load_link``, ``vehicle_endpoint``) and bus access on python-can.

``nodes/`` holds the ``swarmlink``, ``vehicle_bridge`` and composed ``swarmlink_hil`` nodes; ``tools/`` the
benchmark and the capture decoder.
"""
