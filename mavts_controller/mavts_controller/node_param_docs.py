"""Print docs/parameters.md: every node's parameters with unit, default, range and meaning.

The tables come from the nodes' own ParamSpec tables, so they cannot drift
from the code; test_parameter_docs checks the committed file is current.
Regenerate in a ROS shell (``source scripts/activate``):
``python -m mavts_controller.node_param_docs > docs/parameters.md`` in a ROS shell.
"""
from __future__ import annotations

import importlib

from .node_params import parameter_table_markdown

NODES = (
    ("decision", "mavts_controller", "mavts_controller.decision_node"),
    ("controller", "mavts_controller", "mavts_controller.controller_node"),
    ("plant", "mavts_plant", "mavts_plant.plant_node"),
    ("swarmlink", "mavts_swarmlink", "mavts_swarmlink.swarmlink_node"),
    ("vehicle_bridge", "mavts_swarmlink", "mavts_swarmlink.vehicle_bridge_node"),
)

HEADER = """# Node parameters

Generated from the nodes' parameter tables (`python -m mavts_controller.node_param_docs`);
a test keeps this file current. Set them as usual:
`ros2 run <package> <executable> --ros-args -p name:=value`. A value out of its
range stops the node at start-up with exit code 2 and a message naming the
parameter, its value and the bound. `swarmlink_hil` takes the parameters of
both `swarmlink` and `vehicle_bridge`.
"""


def render() -> str:
    parts = [HEADER]
    for executable, package, module in NODES:
        table = parameter_table_markdown(importlib.import_module(module).PARAMETERS)
        parts.append(f"## `{executable}` ({package})\n\n{table}\n")
    return "\n".join(parts)


if __name__ == "__main__":
    print(render(), end="")
