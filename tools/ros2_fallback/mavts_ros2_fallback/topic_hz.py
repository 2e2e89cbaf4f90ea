"""``ros2 topic hz <topic>``: receive rate of a topic, printed once a second.

Messages are taken serialized (``raw=True``): only their arrival time is
used, so deserialisation cost never lowers the measured rate.
"""
from __future__ import annotations

import argparse
import collections
import math
import sys
import time
from dataclasses import dataclass
from typing import Any

from mavts_ros2_fallback import graph
from mavts_ros2_fallback.cli_types import EXIT_FAILURE, positive_float, positive_int

DEFAULT_WINDOW = 10000
REPORT_PERIOD_S = 1.0
HZ_QOS_DEPTH = 10


@dataclass(frozen=True)
class RateStats:
    """Receive-rate figures over a window of arrival times.

    Attributes
    ----------
    rate_hz : float
        1 / mean inter-arrival time [Hz].
    min_s, max_s : float
        Shortest and longest inter-arrival time [s].
    std_dev_s : float
        Population standard deviation of the inter-arrival times [s].
    window : int
        Number of arrival times the figures use.
    """

    rate_hz: float
    min_s: float
    max_s: float
    std_dev_s: float
    window: int

    def report(self) -> str:
        """The two lines ros2cli prints."""
        return (f"average rate: {self.rate_hz:.3f}\n"
                f"\tmin: {self.min_s:.3f}s max: {self.max_s:.3f}s "
                f"std dev: {self.std_dev_s:.5f}s window: {self.window}")


def rate_statistics(arrival_times_s: list[float]) -> RateStats | None:
    """Figures of a sequence of arrival times, None with fewer than two.

    Notes
    -----
    With inter-arrival times :math:`d_k = t_{k+1} - t_k`, k = 1..n:
    rate = n / Σ d_k, std dev = sqrt(Σ (d_k - mean)² / n).

    Raises
    ------
    ValueError
        When the arrival times decrease.
    """
    if len(arrival_times_s) < 2:
        return None
    deltas = [b - a for a, b in zip(arrival_times_s, arrival_times_s[1:])]
    if min(deltas) < 0.0:
        raise ValueError(f"arrival_times_s must not decrease, got a step of {min(deltas)} s")
    mean = sum(deltas) / len(deltas)
    if mean <= 0.0:
        return None
    std = math.sqrt(sum((d - mean) ** 2 for d in deltas) / len(deltas))
    return RateStats(1.0 / mean, min(deltas), max(deltas), std, len(arrival_times_s))


def add_parser(verbs: argparse._SubParsersAction) -> None:
    """Register ``topic hz``."""
    hz = verbs.add_parser("hz", help="Print the average receiving rate to screen")
    hz.add_argument("topic_name", help="Name of the ROS topic to listen to (e.g. '/chatter')")
    hz.add_argument("-w", "--window", type=positive_int, default=DEFAULT_WINDOW,
                    help=f"Window size, in # of messages, for calculating rate (default {DEFAULT_WINDOW})")
    hz.add_argument("--spin-time", type=positive_float, default=graph.DEFAULT_TYPE_WAIT_S, metavar="SECONDS",
                    help=f"How long to wait for the topic to appear (default {graph.DEFAULT_TYPE_WAIT_S})")
    hz.set_defaults(handler=main_hz)


def main_hz(args: argparse.Namespace) -> int:
    with graph.cli_node("hz") as node:
        topic = graph.expand_topic(node, args.topic_name)
        try:
            msg_class = graph.resolve_type(node, topic, None, args.spin_time)
        except ValueError as exc:
            print(str(exc), file=sys.stderr)
            return EXIT_FAILURE
        arrivals: collections.deque[float] = collections.deque(maxlen=args.window)
        state = {"new": 0, "next_report_s": time.monotonic() + REPORT_PERIOD_S}

        def on_message(_serialized: Any) -> None:
            arrivals.append(time.monotonic())
            state["new"] += 1

        qos = graph.qos_for_subscribing(node, topic, HZ_QOS_DEPTH)
        node.create_subscription(msg_class, topic, on_message, qos, raw=True)

        def report_due() -> bool:
            now = time.monotonic()
            if now < state["next_report_s"]:
                return False
            state["next_report_s"] = now + REPORT_PERIOD_S
            stats = rate_statistics(list(arrivals))
            print("no new messages" if state["new"] == 0 or stats is None else stats.report(),
                  flush=True)
            state["new"] = 0
            return False  # never stops by itself; Ctrl-C ends it

        graph.spin_for(node, math.inf, until=report_due)
    return 0

