"""Under mutmut, a mutant's covering tests run fastest first.

mutmut hands each mutant's covering tests to pytest in no particular order (a set), and stops at the first
failure (``-x``). Ordered by the durations mutmut recorded in its coverage pass
(``mutants/mutmut-stats.json``, in the directory the tests run in), a mutant that a fast test kills costs
that test alone instead of whichever slow tests came first; a survivor still runs every covering test.
Outside a mutant's run (no ``MUTANT_UNDER_TEST``, or mutmut's ``stats``/``fail`` passes) the order is
pytest's own.
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

import pytest

STATS_FILE = Path("mutmut-stats.json")
NOT_A_MUTANT = ("", "stats", "fail")


def recorded_durations_s(stats_file: Path = STATS_FILE) -> dict[str, float]:
    """Test node id -> duration [s] from mutmut's stats while a mutant is under test, else empty."""
    if os.environ.get("MUTANT_UNDER_TEST", "") in NOT_A_MUTANT or not stats_file.is_file():
        return {}
    return json.loads(stats_file.read_text(encoding="utf-8")).get("duration_by_test", {})


@pytest.hookimpl(trylast=True)  # after pytest's own reordering by fixture scope, which would regroup them
def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    durations = recorded_durations_s()
    if durations:
        items.sort(key=lambda item: durations.get(item.nodeid, math.inf))  # stable: ties keep pytest's order
