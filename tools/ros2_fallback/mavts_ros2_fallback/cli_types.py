"""Argument types, shared options and exit codes of the fallback commands."""
from __future__ import annotations

import argparse
import math

EXIT_OK = 0
EXIT_FAILURE = 1
# Shell convention for a process ended by SIGINT (128 + 2).
EXIT_INTERRUPTED = 130

QOS_RELIABILITY_CHOICES = ("reliable", "best_effort")
QOS_DURABILITY_CHOICES = ("volatile", "transient_local")


def positive_float(text: str) -> float:
    """argparse type: a finite float > 0 (usage error, exit 2, otherwise)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}") from None
    if not (value > 0.0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer > 0 (usage error, exit 2, otherwise)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer > 0, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be an integer > 0, got {text!r}")
    return value


def add_qos_arguments(parser: argparse.ArgumentParser, depth: int,
                      reliability: str | None, durability: str | None, matched: bool) -> None:
    """``--qos-depth``, ``--qos-reliability``, ``--qos-durability``.

    ``matched`` says in the help that a None default means "match the publishers".
    """
    how = "matched to the publishers" if matched else None
    parser.add_argument("--qos-depth", type=positive_int, default=depth, metavar="N",
                        help=f"Queue size (default {depth})")
    parser.add_argument("--qos-reliability", choices=QOS_RELIABILITY_CHOICES, default=reliability,
                        help=f"Reliability (default {reliability or how})")
    parser.add_argument("--qos-durability", choices=QOS_DURABILITY_CHOICES, default=durability,
                        help=f"Durability (default {durability or how})")
