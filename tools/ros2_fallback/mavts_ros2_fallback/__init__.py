"""A small ``ros2`` command for pip-installed ROS 2 Jazzy, where ros2cli is not available.

A documented fallback, not ros2cli: it provides ``ros2 run``,
``ros2 topic list|info|echo|hz|pub``, ``ros2 node list`` and
``ros2 interface show|list`` with ros2cli's output formats and the most used
options. See README.md for what differs.
"""
__version__ = "0.1.0"
