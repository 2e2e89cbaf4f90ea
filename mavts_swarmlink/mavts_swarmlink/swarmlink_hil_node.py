"""``swarmlink_hil``: the swarmlink and vehicle_bridge nodes composed in one process.

python-can's ``virtual`` bus connects buses inside one process only, so with
the default interface both ends of the bus must live together: one executor
spins both nodes (as composed nodes would). With ``socketcan`` run the two
executables ``swarmlink`` and ``vehicle_bridge`` as separate processes.
"""
from __future__ import annotations

import sys

from .swarmlink_node import SwarmlinkNode
from .vehicle_bridge_node import VehicleBridgeNode
from mavts_controller.node_params import run_nodes


def main(args: list[str] | None = None) -> int:
    return run_nodes([SwarmlinkNode, VehicleBridgeNode], "swarmlink_hil", args)


if __name__ == "__main__":
    sys.exit(main())
