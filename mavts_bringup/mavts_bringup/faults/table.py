"""The fault table: every row, in the order of :data:`model.CATEGORIES`.

Each module below contributes a tuple ``CASES``; this module only collects them, so adding a row means adding
it to its module's ``CASES``.
"""
from __future__ import annotations

from mavts_bringup.faults import can_faults, hil_faults, sim_faults, vehicle_faults
from mavts_bringup.faults.model import CATEGORIES, FaultCase


def all_cases() -> tuple[FaultCase, ...]:
    cases = [*can_faults.CASES, *hil_faults.CASES, *sim_faults.CASES, *vehicle_faults.CASES]
    names = [case.name for case in cases]
    duplicates = sorted({name for name in names if names.count(name) > 1})
    if duplicates:
        raise ValueError(f"fault names must be unique: {', '.join(duplicates)}")
    return tuple(sorted(cases, key=lambda case: CATEGORIES.index(case.category)))


def select(only: list[str] | None) -> tuple[FaultCase, ...]:
    """The rows named in ``only`` (all when None); ValueError names an unknown one and lists the valid names."""
    cases = all_cases()
    if not only:
        return cases
    known = {case.name: case for case in cases}
    unknown = [name for name in only if name not in known]
    if unknown:
        raise ValueError(f"--only: unknown fault {', '.join(unknown)}; valid: {', '.join(known)}")
    return tuple(case for case in cases if case.name in only)
