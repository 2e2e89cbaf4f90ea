"""The mission's state limits, parameters of both the ``decision`` and the ``controller`` node.

Same names and meaning in both: the Decision node validates goals against them, the Controller builds its
NMPC constraints from them, so a launch file sets them once for both.
"""
from __future__ import annotations

from mavts_controller.nodes.node_params import ParamSpec

MISSION_PARAMETERS = (
    ParamSpec("tilt_cos_min", 0.8, "1", "lower bound a of the load tilt band a <= e3'R0e3 (paper 5.1.1)", 0.0, 1.0),
    ParamSpec("tilt_cos_max", 0.85, "1", "upper bound b of the load tilt band e3'R0e3 <= b", 0.0, 1.0),
    ParamSpec("obstacles", [0.0], "m, {E}",
              "spheres as flat [x, y, z, radius, ...]; [0.0] = none (ROS cannot declare an empty array)", -1e4, 1e4),
)
