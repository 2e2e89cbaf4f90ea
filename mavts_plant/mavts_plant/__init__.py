"""The simulated MAVTS plant, free of ROS: load and vehicle dynamics, rotors, actuators, disturbances, monitors.

``study/`` is the offline study built on it (simulator, controllers, metrics, plots, campaign, comparison and
their command lines); ``nodes/`` holds the ``plant`` node.
"""
