"""A node that writes multi-step records in its callbacks (test helper process).

Usage: record_writer.py OUT_FILE [--hang]

Run through ``run_nodes`` like every MAVTS executable. Each timer callback
writes ``begin`` (flushed, so a test sees a callback under way), computes
in Python for about 20 ms, then writes ``end``: a record is whole only if nothing interrupts the callback in between, the way
the recorder's MCAP chunks are. ``destroy_node`` writes ``closed``. With
``--hang`` the first callback after ``ready`` never returns (a stuck node).
Prints ``ready`` once the first record is written.
"""
from __future__ import annotations

import sys
import time

from mavts_controller.nodes.node_params import run_nodes
from rclpy.node import Node

RECORD_COMPUTE_S = 0.02


class RecordWriter(Node):
    def __init__(self, path: str, hang: bool) -> None:
        super().__init__("record_writer")
        self.file = open(path, "w", encoding="utf-8")
        self.hang = hang
        self.records = 0
        self.create_timer(0.001, self.write_record)

    def write_record(self) -> None:
        self.file.write("begin")
        self.file.flush()
        deadline = time.monotonic() + RECORD_COMPUTE_S
        while time.monotonic() < deadline or (self.hang and self.records > 0):
            sum(k * k for k in range(200))  # Python bytecode: where a KeyboardInterrupt would land
        self.file.write(" end\n")
        self.file.flush()
        self.records += 1
        if self.records == 1:
            print("ready", flush=True)

    def destroy_node(self) -> None:
        self.file.write("closed\n")
        self.file.close()
        super().destroy_node()


if __name__ == "__main__":
    sys.exit(run_nodes([lambda: RecordWriter(sys.argv[1], "--hang" in sys.argv[2:])], "record_writer",
                       sys.argv[:1]))
