"""A bus proxy that reports every frame it sends or receives to a callback.

The Swarmlink node uses it to publish raw frames on its debug topic without
the endpoints knowing. ROS-free: the callback gets python-can messages.
"""
from __future__ import annotations

import time
from typing import Callable

import can

FrameCallback = Callable[[can.Message, bool], None]
"""Called with (message, is_rx) for every frame."""


class TappedBus:
    """Forwards ``send``/``recv``/``shutdown`` to ``bus`` and shows each frame to ``on_frame``."""

    def __init__(self, bus: can.BusABC, on_frame: FrameCallback) -> None:
        self.bus = bus
        self.on_frame = on_frame
        self.channel_info = getattr(bus, "channel_info", "")

    def send(self, message: can.Message, timeout: float | None = None) -> None:
        self.bus.send(message, timeout)
        # The endpoints stamp frames with their monotonic clock; a debug view wants wall time.
        shown = can.Message(timestamp=time.time(), arbitration_id=message.arbitration_id,
                            is_extended_id=message.is_extended_id, dlc=message.dlc, data=message.data,
                            is_rx=False, channel=message.channel)
        self.on_frame(shown, False)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        message = self.bus.recv(timeout)
        if message is not None:
            self.on_frame(message, True)
        return message

    def shutdown(self) -> None:
        self.bus.shutdown()
