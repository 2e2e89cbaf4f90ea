"""Fault rows of the load-state sensor (filled below)."""
from __future__ import annotations

from mavts_bringup.faults.model import FaultCase

CASES: tuple[FaultCase, ...] = ()
