"""The whole MAVTS HIL system brought up: the graph table behind ``scripts/mavts hil`` and
``launch/hil.launch.py``, real-time scheduling, HIL metrics and plots, ``bench hil``; ``nodes/`` holds the
scripted ``operator`` and the ``recorder``."""
