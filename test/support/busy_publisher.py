"""A node that is almost always inside a publishing callback (test helper process).

Usage: busy_publisher.py

Run through ``run_nodes`` like every MAVTS executable, so a SIGINT nearly
always lands while a callback is publishing: the race between rclpy's
signal handler shutting the context down and the callback's next publish.
Prints ``ready`` once the first callback has run and ``bursts 3`` after the third.
"""
from __future__ import annotations

import sys

from mavts_controller.nodes.node_params import run_nodes
from rclpy.node import Node
from std_msgs.msg import String

MESSAGES_PER_CALLBACK = 2000
BURSTS_REPORTED = 3


class BusyPublisher(Node):
    def __init__(self) -> None:
        super().__init__("busy_publisher")
        self.publisher = self.create_publisher(String, "busy", 10)
        self.bursts = 0
        self.create_timer(0.001, self.publish_burst)

    def publish_burst(self) -> None:
        for _ in range(MESSAGES_PER_CALLBACK):
            self.publisher.publish(String(data="x" * 100))
        self.bursts += 1
        if self.bursts == 1:
            print("ready", flush=True)
        elif self.bursts == BURSTS_REPORTED:
            print(f"bursts {BURSTS_REPORTED}", flush=True)


if __name__ == "__main__":
    sys.exit(run_nodes([BusyPublisher], "busy_publisher"))
