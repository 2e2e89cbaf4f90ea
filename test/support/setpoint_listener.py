"""Receive one mavts_msgs/VehicleSetpointArray and print it as JSON (test helper process).

Usage: setpoint_listener.py TOPIC TIMEOUT_S; exit 1 when nothing arrives in time.
"""
from __future__ import annotations

import json
import sys
import time

import rclpy

from mavts_msgs.msg import VehicleSetpointArray


def main() -> int:
    topic, timeout_s = sys.argv[1], float(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node("setpoint_listener")
    received: list[VehicleSetpointArray] = []
    node.create_subscription(VehicleSetpointArray, topic, received.append, 10)
    deadline = time.monotonic() + timeout_s
    try:
        while not received and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    if not received:
        return 1
    message = received[0]
    print(json.dumps({
        "frame_id": message.header.frame_id,
        "tick": message.tick,
        "load_state_stamp": [message.load_state_stamp.sec, message.load_state_stamp.nanosec],
        "setpoints": [{
            "vehicle_id": s.vehicle_id,
            "attitude_wxyz": [s.attitude.w, s.attitude.x, s.attitude.y, s.attitude.z],
            "body_rate": [s.body_rate.x, s.body_rate.y, s.body_rate.z],
            "thrust_n": s.thrust_n,
        } for s in message.setpoints],
    }))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
