"""``ros2 bag info | record | play``: rosbag2 directories with MCAP storage.

The bag format and its writer are the project's (:mod:`mavts_bringup.bag`,
:mod:`mavts_bringup.bag_ros`): the HIL recorder node writes the same bags, so
``ros2 bag info|play`` work on a HIL run's ``recording/`` as on a bag recorded
here, and a real rosbag2 (``/opt/ros/jazzy``) reads both. ``mavts_bringup`` must
therefore be importable (``source scripts/activate``).

Recording and playing stop on Ctrl-C (or SIGTERM) between two callbacks, never
inside a write: the bag is closed (MCAP summary, then ``metadata.yaml``) and the
command exits 0.
"""
from __future__ import annotations

import argparse
import contextlib
import datetime
import signal
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from mavts_ros2_fallback import graph
from mavts_ros2_fallback.cli_types import EXIT_FAILURE, positive_float

DEFAULT_POLLING_INTERVAL_MS = 100
# A finite play waits at most this long for every reliable reader to acknowledge its last messages.
ACK_TIMEOUT_S = 2.0
# A process started next to others often discovers them only after 2-2.5 s (graph.settle_graph).
DEFAULT_PLAY_DELAY_S = 3.0


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register ``bag`` and its verbs."""
    bag = subparsers.add_parser("bag", help="Various rosbag related sub-commands")
    verbs = bag.add_subparsers(dest="verb", metavar="<verb>", required=True)

    info = verbs.add_parser("info", help="Print information about a bag to the screen")
    info.add_argument("bag_path", type=Path, help="Bag directory to open")
    info.set_defaults(handler=main_info)

    record = verbs.add_parser("record", help="Record ROS data to a bag")
    record.add_argument("topics", nargs="*", default=[], help="List of topics to record")
    record.add_argument("-a", "--all", action="store_true", help="Record all topics")
    record.add_argument("-o", "--output", type=Path, default=None,
                        help="Destination of the bag directory (default rosbag2_YYYY_MM_DD-HH_MM_SS); "
                             "it must not exist")
    record.add_argument("--include-hidden-topics", action="store_true",
                        help="Record hidden topics as well (with --all)")
    record.add_argument("-p", "--polling-interval", type=positive_float, default=DEFAULT_POLLING_INTERVAL_MS,
                        metavar="MS", help=f"Time between searches for new topics, in ms "
                                           f"(default {DEFAULT_POLLING_INTERVAL_MS})")
    record.set_defaults(handler=main_record)

    play = verbs.add_parser("play", help="Play back ROS data from a bag")
    play.add_argument("bag_path", type=Path, help="Bag directory to open")
    play.add_argument("-r", "--rate", type=positive_float, default=1.0, help="Rate at which to play back messages")
    play.add_argument("--topics", nargs="+", default=None, metavar="TOPIC", help="Topics to replay (default all)")
    play.add_argument("-l", "--loop", action="store_true", help="Enable loop playback (until Ctrl-C)")
    play.add_argument("-d", "--delay", type=float, default=DEFAULT_PLAY_DELAY_S, metavar="SECONDS",
                      help=f"Longest wait between creating the publishers and the first message, for "
                           f"discovery: play starts once every replayed topic has a subscriber, or after "
                           f"this time (default {DEFAULT_PLAY_DELAY_S})")
    play.set_defaults(handler=main_play)


def _bag_modules() -> tuple[Any, Any]:
    try:
        from mavts_bringup import bag, bag_ros
    except ImportError as exc:
        raise SystemExit(f"ros2 bag needs the mavts_bringup package (source scripts/activate): {exc}") from None
    return bag, bag_ros


def format_size(size_bytes: int) -> str:
    """``16.7 KiB`` style, as ``ros2 bag info`` prints sizes."""
    value, unit = float(size_bytes), "B"
    for unit in ("B", "KiB", "MiB", "GiB", "TiB"):
        if value < 1024.0 or unit == "TiB":
            break
        value /= 1024.0
    return f"{int(value)} B" if unit == "B" else f"{value:.1f} {unit}"


def format_time(ns: int) -> str:
    """``Dec 18 2026 03:20:11.123456789 (1797565211.123456789)`` (local time)."""
    sec, nsec = divmod(ns, 1_000_000_000)
    clock = datetime.datetime.fromtimestamp(sec).strftime("%b %d %Y %H:%M:%S")
    return f"{clock}.{nsec:09d} ({sec}.{nsec:09d})"


def _read_info(bag: Any, path: Path) -> Any:
    """The bag's metadata, or None with the reason printed."""
    try:
        return bag.read_info(path)
    except bag.BagError as exc:
        print(str(exc), file=sys.stderr)
        return None


def main_info(args: argparse.Namespace) -> int:
    bag, _ = _bag_modules()
    info = _read_info(bag, args.bag_path)
    if info is None:
        return EXIT_FAILURE
    label = 19  # rosbag2 aligns the values after the longest label
    rows = [("Files:", "\n".join(f.name if k == 0 else " " * label + f.name for k, f in enumerate(info.files))),
            ("Bag size:", format_size(sum(info.file_sizes))), ("Storage id:", info.storage_identifier),
            ("ROS Distro:", "jazzy"), ("Duration:", f"{info.duration_ns / 1e9:.9f}s"),
            ("Start:", format_time(info.start_ns)), ("End:", format_time(info.start_ns + info.duration_ns)),
            ("Messages:", str(info.message_count))]
    print()
    for name, value in rows:
        print(f"{name:<{label}}{value}")
    topics = [f"Topic: {t.name} | Type: {t.type_name} | Count: {t.message_count} | "
              f"Serialization Format: {t.serialization_format}" for t in info.topics]
    print(f"{'Topic information:':<{label}}" + ("\n" + " " * label).join(topics))
    print(f"{'Service:':<{label}}0")
    print("Service information: ")
    return 0


@contextlib.contextmanager
def stop_on_signals() -> Iterator[dict[str, bool]]:
    """``{"stop": bool}`` set by SIGINT/SIGTERM instead of an exception inside a callback; handlers restored."""
    state = {"stop": False}

    def on_signal(_signum: int, _frame: Any) -> None:
        state["stop"] = True

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield state
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


def _say(text: str) -> None:
    print(f"[INFO] [ros2 bag record]: {text}", file=sys.stderr, flush=True)


def main_record(args: argparse.Namespace) -> int:
    if not args.all and not args.topics:
        print("Need to specify topics to record or --all", file=sys.stderr)
        return EXIT_FAILURE
    bag, bag_ros = _bag_modules()
    output = args.output or Path(datetime.datetime.now().strftime("rosbag2_%Y_%m_%d-%H_%M_%S"))
    with stop_on_signals() as state, graph.cli_node("bag_record") as node:
        named = {graph.expand_topic(node, t) for t in args.topics}

        def wanted(topic: str) -> bool:
            if topic in named:
                return True
            hidden = any(part.startswith(graph.HIDDEN_PREFIX) for part in topic.split("/"))
            return args.all and (args.include_hidden_topics or not hidden)

        try:
            writer = bag.BagWriter(output, library="ros2 bag record (mavts fallback, mcap-python)")
        except bag.BagError as exc:
            print(str(exc), file=sys.stderr)
            return EXIT_FAILURE
        try:
            recorder = bag_ros.TopicRecorder(node, writer, wanted, _say)
            _say(f"Recording to {output}...")
            while not state["stop"]:
                recorder.scan()
                graph.spin_for(node, args.polling_interval / 1000.0, until=lambda: state["stop"])
        finally:
            metadata = writer.close()["rosbag2_bagfile_information"]
        _say(f"Recording stopped: {metadata['message_count']} messages on "
             f"{len(metadata['topics_with_message_count'])} topics in {output}")
    return 0


def main_play(args: argparse.Namespace) -> int:
    bag, bag_ros = _bag_modules()
    info = _read_info(bag, args.bag_path)
    if info is None:
        return EXIT_FAILURE
    known = {t.name: t for t in info.topics}
    selected = list(known) if args.topics is None else args.topics
    unknown = [t for t in selected if t not in known]
    if unknown:
        print(f"not in the bag: {', '.join(unknown)} (it holds {', '.join(sorted(known))})", file=sys.stderr)
        return EXIT_FAILURE
    with stop_on_signals() as state, graph.cli_node("bag_play") as node:
        try:
            publishers = {t: node.create_publisher(bag_ros.message_class(known[t].type_name), t,
                                                   bag_ros.playback_qos(known[t].offered_qos)) for t in selected}
        except (ImportError, AttributeError, ValueError) as exc:
            print(f"cannot publish the bag's types: {exc}", file=sys.stderr)
            return EXIT_FAILURE
        graph.spin_for(node, max(args.delay, 0.0), until=lambda: state["stop"] or all(
            p.get_subscription_count() > 0 for p in publishers.values()))
        while not state["stop"]:
            started_s = time.monotonic()
            for topic, log_ns, _publish_ns, data in bag.iter_raw(args.bag_path, selected):
                due_s = started_s + (log_ns - info.start_ns) * 1e-9 / args.rate
                graph.spin_for(node, due_s - time.monotonic(), until=lambda: state["stop"])
                if state["stop"]:
                    break
                publishers[topic].publish(data)  # the recorded CDR bytes, unchanged
            if not args.loop:
                break
        from rclpy.duration import Duration
        from rclpy.qos import ReliabilityPolicy

        for publisher in publishers.values():
            if publisher.qos_profile.reliability == ReliabilityPolicy.RELIABLE and not state["stop"]:
                publisher.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S))
        graph.spin_for(node, 0.1 if not state["stop"] else 0.0)
    return 0
