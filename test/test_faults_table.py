"""The fault table's machinery: registry, command line, JSON schema and the generated doc section."""
from __future__ import annotations

import json
from pathlib import Path

import pytest
from mavts_bringup.faults import cli
from mavts_bringup.faults.model import CATEGORIES, FaultCase, FaultContext, FaultResult
from mavts_bringup.faults.table import all_cases
from support.project import REPO

DOC = REPO / "mavts_bringup" / "docs" / "faults.md"
JSON_KEYS = {"name", "category", "injected", "detected", "detection_time_s", "behaviour_held", "recovered",
             "min_obstacle_clearance_m"}


def _case(run) -> FaultCase:
    return FaultCase(name="probe", category="can", fault="f", detection="d", reaction="r", recovery="v",
                     test="t", run=run)


def test_rows_have_unique_names_and_known_categories() -> None:
    cases = all_cases()
    assert len({c.name for c in cases}) == len(cases)
    assert all(c.category in CATEGORIES for c in cases)
    assert [CATEGORIES.index(c.category) for c in cases] == sorted(CATEGORIES.index(c.category) for c in cases)


def test_a_category_outside_the_table_is_refused() -> None:
    with pytest.raises(ValueError, match="category 'bus' is not one of node, link, can"):
        FaultResult(name="x", category="bus", injected=True, detected=True, detection_time_s=0.0,
                    behaviour_held=True, recovered=True)


def test_a_row_that_raises_is_a_failing_row_with_the_error(tmp_path: Path) -> None:
    def broken(_ctx: FaultContext) -> FaultResult:
        raise RuntimeError("bus exploded")

    result = cli.run_case(_case(broken), tmp_path, seed=3)
    assert not result.passed and result.detail == "error: RuntimeError: bus exploded"
    assert "bus exploded" in (tmp_path / "probe" / "error.txt").read_text()


def test_json_rows_carry_the_documented_keys_and_no_infinities() -> None:
    row = FaultResult(name="x", category="sensor", injected=True, detected=True, detection_time_s=0.02,
                      behaviour_held=True, recovered=True, min_obstacle_clearance_m=float("inf"),
                      margins={"tilt": float("nan"), "rate": 0.5}).to_json()
    assert JSON_KEYS <= set(row)
    assert row["min_obstacle_clearance_m"] is None and row["margins"] == {"tilt": None, "rate": 0.5}
    assert row["passed"] is True
    json.dumps(row, allow_nan=False)


def test_unknown_only_names_the_fault_and_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["--only", "no_such_fault"])
    assert exc.value.code == 2
    assert "--only: unknown fault no_such_fault" in capsys.readouterr().err


def test_results_table_marks_a_failing_row() -> None:
    rows = [FaultResult(name="held", category="can", injected=True, detected=True, detection_time_s=0.01,
                        behaviour_held=True, recovered=True).to_json(),
            FaultResult(name="dropped", category="node", injected=True, detected=True, detection_time_s=0.3,
                        behaviour_held=False, recovered=True, detail="fell").to_json()]
    table = cli.results_table(rows)
    assert "| `held` | can | yes | yes | 0.010 | yes | yes | - | - | pass |" in table
    assert "| `dropped` | node | yes | yes | 0.300 | NO | yes | - | - | **FAIL** | fell |" in table


def test_the_doc_table_is_generated_from_the_registry() -> None:
    text = DOC.read_text()
    assert cli.render_doc(text, None) == text, "regenerate: python -m mavts_bringup.faults --doc " + str(DOC)
