"""CAN bus parameters shared by the ``swarmlink`` and ``vehicle_bridge`` nodes (both ends of one bus)."""
from __future__ import annotations

from mavts_controller.nodes.node_params import ParameterError, ParamSpec

from mavts_swarmlink.bus import BusConfig
from mavts_swarmlink.protocol import DEFAULT_MAX_THRUST_N, THRUST_FULL_SCALE_N

BUS_PARAMETERS = (
    ParamSpec("can_interface", "virtual", "", "python-can interface: virtual (in-process), socketcan, or any other"),
    ParamSpec("can_channel", "swarmlink", "", "channel: virtual bus name, vcan0, can0, ..."),
    ParamSpec("can_log_path", "", "", "log every frame here (.log candump, .asc, .blf); empty = no log"),
    ParamSpec("vehicle_ids", [1, 2, 3], "", "Swarmlink node ids of the vehicles", 1, 14),
    ParamSpec("max_thrust_n", DEFAULT_MAX_THRUST_N, "N", "T_m: setpoints above it are refused, never sent", 0.1,
              THRUST_FULL_SCALE_N),
)


def bus_config(values: dict) -> BusConfig:
    try:
        return BusConfig(interface=values["can_interface"], channel=values["can_channel"],
                         log_path=values["can_log_path"] or None)
    except ValueError as error:
        raise ParameterError(str(error)) from error
