"""Fixture scopes of the tests."""
from __future__ import annotations

import os

import pytest


def shared_scope(fixture_name: str, config: pytest.Config) -> str:
    """Scope of a fixture that builds an object under test once for its module (a tube, a codec).

    ``module``, except in the coverage pass of ``scripts/mavts mutation`` (mutmut sets
    ``MUTANT_UNDER_TEST=stats``): mutmut credits a call to the test during which it runs, so an
    object built once would count for the first test only and its constructor's mutants would be
    judged by that test alone. There each test builds its own.
    """
    return "function" if os.environ.get("MUTANT_UNDER_TEST") == "stats" else "module"
