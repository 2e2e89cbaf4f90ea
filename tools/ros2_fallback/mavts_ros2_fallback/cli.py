"""Entry point of the fallback ``ros2`` command (console script ``ros2``).

Every command defaults ``ROS_AUTOMATIC_DISCOVERY_RANGE`` to ``LOCALHOST``
(the project's rule: DDS discovery must not leave loopback) before any ROS
library is loaded; an explicit value set by the user wins. Ctrl-C ends a
command without a traceback: streaming verbs (echo, hz, pub) exit 0 as
ros2cli's do, anything interrupted elsewhere exits 130.
"""
from __future__ import annotations

import argparse
import os
import sys

from mavts_ros2_fallback import (__version__, bag_cmd, interface_cmd, node_cmd, param_cmd, run_cmd, service_cmd,
                                  topic_cmd)
from mavts_ros2_fallback.cli_types import EXIT_INTERRUPTED, EXIT_OK

STREAMING_VERBS = frozenset({"echo", "hz", "pub", "record", "play"})
# (command, verb) -> (attribute, default) of an optional last positional.
TRAILING_OPTIONAL_POSITIONALS: dict[tuple[str, str | None], tuple[str, object]] = {
    ("topic", "echo"): ("message_type", None),
    ("topic", "pub"): ("values", None),
    ("service", "call"): ("values", "{}"),
}


def build_parser() -> argparse.ArgumentParser:
    """The ``ros2`` argument parser with all commands."""
    parser = argparse.ArgumentParser(
        prog="ros2",
        description="ros2 fallback for pip-installed ROS 2 (subset of ros2cli; see its README)")
    parser.add_argument("--version", action="version", version=f"%(prog)s fallback {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="<command>", required=True)
    bag_cmd.add_parser(commands)
    interface_cmd.add_parser(commands)
    node_cmd.add_parser(commands)
    param_cmd.add_parser(commands)
    run_cmd.add_parser(commands)
    service_cmd.add_parser(commands)
    topic_cmd.add_parser(commands)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one ``ros2`` command; returns the process exit status."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    parser = build_parser()
    args, extras = parser.parse_known_args(argv)
    # argparse binds an optional trailing positional before any option, so
    # `echo /t --once pkg/msg/T` or `pub /t pkg/msg/T --once '{...}'` leave
    # the last positional over: give it back to its argument.
    trailing = TRAILING_OPTIONAL_POSITIONALS.get((args.command, getattr(args, "verb", None)))
    if trailing and len(extras) == 1 and not extras[0].startswith("-") \
            and getattr(args, trailing[0]) == trailing[1]:
        setattr(args, trailing[0], extras.pop())
    if extras:
        parser.error(f"unrecognized arguments: {' '.join(extras)}")
    try:
        return int(args.handler(args) or 0)
    except KeyboardInterrupt:
        return EXIT_OK if getattr(args, "verb", None) in STREAMING_VERBS else EXIT_INTERRUPTED
    except BrokenPipeError:
        # `ros2 topic echo ... | head`: the reader left; not an error of ours.
        _silence_stdout()
        return EXIT_OK


def _silence_stdout() -> None:
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())


if __name__ == "__main__":
    raise SystemExit(main())
