"""Fault rows: can_faults (filled in by its owner)."""
from __future__ import annotations

from mavts_bringup.faults.model import FaultCase

CASES: tuple[FaultCase, ...] = ()
