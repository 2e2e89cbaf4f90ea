"""Publish a mavts_msgs/VehicleSetpointArray with known values (test helper process).

Usage: setpoint_talker.py TOPIC COUNT PERIOD_S
"""
from __future__ import annotations

import sys

import rclpy
from mavts_controller.nodes.node_params import spin_until_stopped

from mavts_msgs.msg import VehicleSetpoint, VehicleSetpointArray


def known_message(tick: int) -> VehicleSetpointArray:
    message = VehicleSetpointArray()
    message.header.frame_id = "world"
    message.tick = tick
    message.load_state_stamp.sec = 12
    message.load_state_stamp.nanosec = 345
    for vehicle_id in (1, 2, 3):
        setpoint = VehicleSetpoint()
        setpoint.vehicle_id = vehicle_id
        setpoint.attitude.w = 0.5
        setpoint.attitude.x = 0.5
        setpoint.attitude.y = -0.5
        setpoint.attitude.z = 0.5
        setpoint.body_rate.x = 0.1 * vehicle_id
        setpoint.body_rate.y = -0.25
        setpoint.body_rate.z = 1.5
        setpoint.thrust_n = 10.0 + vehicle_id
        message.setpoints.append(setpoint)
    return message


def main() -> None:
    topic, count, period_s = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
    rclpy.init()
    node = rclpy.create_node("setpoint_talker")
    publisher = node.create_publisher(VehicleSetpointArray, topic, 10)
    sent = {"n": 0}

    def publish() -> None:
        publisher.publish(known_message(sent["n"]))
        sent["n"] += 1
        if sent["n"] >= count:
            raise SystemExit(0)

    node.create_timer(period_s, publish)
    try:
        spin_until_stopped(lambda: rclpy.spin(node), node.get_logger())
    except SystemExit:  # sent its count
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
