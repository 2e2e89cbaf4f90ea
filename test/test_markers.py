"""The ``ros`` and ``vcan`` markers are set by conftest from fixtures and imports, so no test can forget them.

A throw-away suite is collected with this directory's own conftest in a child pytest: each of its tests is a
way a test can need ROS (or not), and exactly the ones that do must carry the ``ros`` marker that
``-m "not ros"`` deselects.
"""
from __future__ import annotations

import os

import pytest
from support.imports import imports_ros
from support.project import PYTHON_PACKAGES, REPO, TEST_DIR

SYNTHETIC_SUITE = {
    "test_core": """
        from mavts_controller.so3 import exp_so3  # a core module: no ROS behind it

        def test_pure():
            assert exp_so3([0.0, 0.0, 0.0]).shape == (3, 3)

        def test_paper_fixture(paper_airframe):
            pass
        """,
    "test_fixtures": """
        import pytest

        @pytest.fixture
        def wrapped_env(ros_env):
            return ros_env

        def test_ros_env(ros_env):
            pass

        def test_through_another_fixture(wrapped_env):
            pass

        def test_rclpy_in_process(rclpy):
            pass

        def test_bus(vcan0):
            pass

        def test_neither(tmp_path):
            pass
        """,
    "test_harness": """
        from ros_harness import spin_until

        def test_module_imports_the_harness():
            pass
        """,
    "test_lazy_node_import": """
        def test_imports_a_node_module_in_its_body():
            from mavts_controller.nodes.node_params import spin_until_stopped  # rclpy behind it
        """,
}
ROS_TESTS = {
    "test_fixtures.py::test_ros_env",
    "test_fixtures.py::test_through_another_fixture",
    "test_fixtures.py::test_rclpy_in_process",
    "test_harness.py::test_module_imports_the_harness",
    "test_lazy_node_import.py::test_imports_a_node_module_in_its_body",
}
ALL_TESTS = ROS_TESTS | {"test_core.py::test_pure", "test_core.py::test_paper_fixture",
                         "test_fixtures.py::test_bus", "test_fixtures.py::test_neither"}


MARKER_REPORT = """
    def pytest_collection_finish(session):
        for item in session.items:
            print("MARKS", item.nodeid, *sorted({mark.name for mark in item.iter_markers()}))
    """


@pytest.mark.slow
def test_conftest_sets_ros_from_fixtures_and_imports_and_vcan_from_its_fixture(pytester: pytest.Pytester,
                                                                              monkeypatch: pytest.MonkeyPatch) -> None:
    pytester.makeconftest((TEST_DIR / "conftest.py").read_text())
    pytester.makepyfile(marker_report=MARKER_REPORT, **SYNTHETIC_SUITE)
    importable = [str(pytester.path), str(TEST_DIR), *(str(REPO / package) for package in PYTHON_PACKAGES)]
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([*importable, os.environ.get("PYTHONPATH", "")]))
    # A child pytest: the suite's imports (rclpy among them) stay out of this process.
    result = pytester.runpytest_subprocess("--collect-only", "-q", "-p", "no:cacheprovider", "-p", "marker_report")
    assert result.ret == pytest.ExitCode.OK, result.stdout.str()
    marks = {fields[1]: set(fields[2:]) for fields in (line.split() for line in result.stdout.lines)
             if fields[:1] == ["MARKS"]}
    assert set(marks) == ALL_TESTS
    assert {test for test, names in marks.items() if "ros" in names} == ROS_TESTS
    assert {test for test, names in marks.items() if "vcan" in names} == {"test_fixtures.py::test_bus"}


def test_import_analysis_follows_project_modules() -> None:
    """ROS behind a project module counts; a core module, however much it imports, does not."""
    assert "ros_harness" in imports_ros(TEST_DIR / "test_plant_node.py")
    assert imports_ros(TEST_DIR / "test_so3.py") == []
    assert imports_ros(TEST_DIR / "test_algorithm.py") == []
