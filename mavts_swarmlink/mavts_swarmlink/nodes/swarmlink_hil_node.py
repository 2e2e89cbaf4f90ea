"""``swarmlink_hil``: the swarmlink and vehicle_bridge nodes composed in one process.

python-can's ``virtual`` bus connects buses inside one process only, so with
the default interface both ends of the bus must live together: one executor
spins both nodes (as composed nodes would). With ``socketcan`` run the two
executables ``swarmlink`` and ``vehicle_bridge`` as separate processes.
"""
from __future__ import annotations

import sys

from mavts_controller.nodes.node_params import run_nodes

from mavts_swarmlink.nodes.swarmlink_node import SwarmlinkNode
from mavts_swarmlink.nodes.vehicle_bridge_node import VehicleBridgeNode


def main(args: list[str] | None = None) -> int:
    return run_nodes([SwarmlinkNode, VehicleBridgeNode], "swarmlink_hil", args)


if __name__ == "__main__":
    sys.exit(main())
