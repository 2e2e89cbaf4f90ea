"""``ros2 topic pub [--once | -t N] [-r HZ] <topic> <type> '<yaml values>'``."""
from __future__ import annotations

import argparse
import math
import sys
import time
from typing import Any

from mavts_ros2_fallback import graph, msg_yaml
from mavts_ros2_fallback.cli_types import (EXIT_FAILURE, add_qos_arguments, positive_float,
                                           positive_int)

DEFAULT_RATE_HZ = 1.0
DEFAULT_KEEP_ALIVE_S = 0.1
# With a finite number of messages, wait at most this long for every matched
# reliable reader to acknowledge them before the process (and its writer) ends.
ACK_TIMEOUT_S = 2.0
# Reliable + transient-local, depth 1: matches reliable and best-effort, volatile and
# transient-local readers alike, and a late `echo` still gets the last message.
PUB_QOS_DEPTH = 1
PUB_QOS_RELIABILITY = "reliable"
PUB_QOS_DURABILITY = "transient_local"


def add_parser(verbs: argparse._SubParsersAction) -> None:
    """Register ``topic pub``."""
    pub = verbs.add_parser("pub", help="Publish a message to a topic")
    pub.add_argument("topic_name", help="Name of the ROS topic to publish to (e.g. '/chatter')")
    pub.add_argument("message_type", help="Type of the ROS message (e.g. 'std_msgs/msg/String')")
    pub.add_argument("values", nargs="?", default=None,
                     help="Values to fill the message with in YAML format (e.g. '{data: Hello}'); "
                          "a Time given as 'now' and a Header given as 'auto' get the current time")
    pub.add_argument("-r", "--rate", type=positive_float, default=DEFAULT_RATE_HZ, metavar="N",
                     help=f"Publishing rate in Hz (default {DEFAULT_RATE_HZ})")
    pub.add_argument("-p", "--print", dest="print_nth", type=int, default=1, metavar="N",
                     help="Only print every N-th published message (0 prints none; default 1)")
    count = pub.add_mutually_exclusive_group()
    count.add_argument("-1", "--once", action="store_true", help="Publish one message and exit")
    count.add_argument("-t", "--times", type=positive_int, default=None, metavar="N",
                       help="Publish this number of times and then exit")
    pub.add_argument("-w", "--wait-matching-subscriptions", type=int, default=None, metavar="N",
                     help="Wait until N matching subscriptions exist before publishing "
                          "(default 1 with --once/--times, else 0)")
    pub.add_argument("--max-wait-time-secs", type=positive_float, default=None, metavar="SECONDS",
                     help="Give up (status 1) when the subscriptions do not appear within this time")
    pub.add_argument("--keep-alive", type=float, default=DEFAULT_KEEP_ALIVE_S, metavar="SECONDS",
                     help=f"Keep the publisher alive this long after the last message "
                          f"(default {DEFAULT_KEEP_ALIVE_S})")
    add_qos_arguments(pub, PUB_QOS_DEPTH, PUB_QOS_RELIABILITY, PUB_QOS_DURABILITY, matched=False)
    pub.set_defaults(handler=main_pub)


def _qos(args: argparse.Namespace) -> Any:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=args.qos_depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy[args.qos_reliability.upper()],
                      durability=DurabilityPolicy[args.qos_durability.upper()])


def _zero_time() -> Any:
    from builtin_interfaces.msg import Time

    return Time()


def main_pub(args: argparse.Namespace) -> int:
    if args.wait_matching_subscriptions is not None and args.wait_matching_subscriptions < 0:
        print(f"--wait-matching-subscriptions must be >= 0, got {args.wait_matching_subscriptions}",
              file=sys.stderr)
        return EXIT_FAILURE
    try:
        msg_class = msg_yaml.import_type(args.message_type)
        values = msg_yaml.parse_values(args.values or "{}")
        # Validate before touching DDS; a zero Time stands in for 'now'.
        msg_yaml.fill_message(msg_class(), values, now=_zero_time)
    except ValueError as exc:
        print(str(exc), file=sys.stderr)
        return EXIT_FAILURE
    total = 1 if args.once else args.times
    wait_for = args.wait_matching_subscriptions
    if wait_for is None:
        wait_for = 1 if total is not None else 0
    with graph.cli_node("pub") as node:
        topic = graph.expand_topic(node, args.topic_name)
        publisher = node.create_publisher(msg_class, topic, _qos(args))
        if wait_for > 0:
            print(f"Waiting for at least {wait_for} matching subscription(s)...", flush=True)
            matched = graph.spin_for(node, args.max_wait_time_secs or math.inf,
                                     until=lambda: publisher.get_subscription_count() >= wait_for)
            if not matched:
                print(f"Timed out waiting for {wait_for} subscription(s) on {topic}", file=sys.stderr)
                return EXIT_FAILURE
        print("publisher: beginning loop", flush=True)

        def now() -> Any:
            return node.get_clock().now().to_msg()

        period_s = 1.0 / args.rate
        next_s = time.monotonic()
        count = 0
        while total is None or count < total:
            # Refill each time so 'now'/'auto' stamps are fresh.
            msg = msg_yaml.fill_message(msg_class(), values, now=now)
            publisher.publish(msg)
            count += 1
            if args.print_nth > 0 and count % args.print_nth == 0:
                print(f"publishing #{count}: {msg!r}\n", flush=True)
            if total is not None and count >= total:
                break
            next_s += period_s
            graph.spin_for(node, next_s - time.monotonic())
        if args.qos_reliability == "reliable":
            from rclpy.duration import Duration

            publisher.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S))
        graph.spin_for(node, args.keep_alive)
    return 0
