"""``scripts/mavts mutation``: mutmut on a toy package with a known surviving mutant, and the report."""
from __future__ import annotations

from pathlib import Path

import pytest
from mavts_controller.tools import mutation
from mavts_controller.tools.mutation_targets import TARGETS, MutationTarget
from support.project import REPO, call_main, run_module

TOY = Path(__file__).resolve().parent / "fixtures" / "mutation_toy"
TOY_TARGET = MutationTarget("toy", ("toy_pkg/band.py",), ("check_band.py",))
EDGE_MUTANT = "toy_pkg.band.x_inside__mutmut_"


def toy_sources(equivalents: dict[str, str] | None = None) -> mutation.Sources:
    return mutation.Sources({"toy_pkg": TOY / "toy_pkg"}, TOY / "tests", equivalents=equivalents or {})


@pytest.fixture(scope="module")
def toy_staging(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    staging = tmp_path_factory.mktemp("mutation") / "toy"
    return staging, mutation.run_target(TOY_TARGET, toy_sources(), staging, jobs=1)


@pytest.fixture(scope="module")
def toy_report(toy_staging: tuple[Path, dict]) -> dict:
    return toy_staging[1]


@pytest.mark.slow  # mutmut on the toy package: ~10 s
def test_the_known_survivor_is_reported_with_file_line_and_diff(toy_report: dict) -> None:
    survivors = {s["diff"]: s for s in toy_report["survivors"]}
    edge = [s for diff, s in survivors.items() if "+    return low < x <= high" in diff]
    assert len(edge) == 1, toy_report["survivors"]
    assert edge[0]["status"] == "survived"
    assert edge[0]["line"] == 6
    assert edge[0]["file"].endswith("mutation_toy/toy_pkg/band.py")
    assert edge[0]["name"].startswith(EDGE_MUTANT)
    assert "-    return low <= x <= high" in edge[0]["diff"]


@pytest.mark.slow  # mutmut on the toy package: ~10 s
def test_the_score_counts_killed_over_all_mutants(toy_report: dict) -> None:
    assert toy_report["mutants"] == toy_report["killed"] + toy_report["survived"] + toy_report["no tests"]
    assert toy_report["killed"] >= 1, "high + low in width must fail the test"
    assert toy_report["survived"] >= 1
    assert toy_report["score_percent"] == pytest.approx(100.0 * toy_report["killed"] / toy_report["mutants"])
    report = mutation.summary({"toy": toy_report})
    figure = report["figures"]["mutation_score_percent"]
    assert figure == {"value": toy_report["score_percent"], "unit": "%", "target": ">= 85"}


@pytest.mark.slow  # mutmut on the toy package: ~10 s
def test_an_equivalent_mutant_leaves_the_denominator(toy_staging: tuple[Path, dict], tmp_path: Path) -> None:
    staging, report = toy_staging
    name = next(s["name"] for s in report["survivors"] if s["status"] == "survived")
    doc = tmp_path / "mutation.md"
    doc.write_text(f"# Equivalent mutants\n\n- `{name}`: the test's reason\n- not a mutant line\n")
    equivalents = mutation.read_equivalents(doc)
    assert equivalents == {name: "the test's reason"}
    again = mutation.collect(TOY_TARGET, toy_sources(equivalents), staging)
    assert again["equivalent"] == 1 and again["survived"] == report["survived"] - 1
    listed = next(s for s in again["survivors"] if s["name"] == name)
    assert listed["status"] == "equivalent" and listed["reason"] == "the test's reason"
    assert again["score_percent"] == pytest.approx(100.0 * report["killed"] / (report["mutants"] - 1))


def test_function_patterns_follow_mutmut_names() -> None:
    target = TARGETS["nmpc_acceptance"]
    patterns = mutation.mutant_patterns(target)
    assert "mavts_controller.mpc.nominal_mpc.x\u01c1NominalMpc\u01c1solve__mutmut_*" in patterns
    assert mutation.mutant_patterns(TOY_TARGET) == []
    with pytest.raises(ValueError, match="not in files"):
        MutationTarget("bad", ("a/b.py",), ("t.py",), {"a/c.py": ("f",)})


def test_every_target_names_existing_files_and_tests() -> None:
    for target in TARGETS.values():
        for path in target.files:
            package, _, rest = path.partition("/")
            assert (REPO / package / package / rest).is_file(), path
        for test in target.tests:
            path, _, name = test.partition("::")
            assert (REPO / "test" / path).is_file(), test
            assert not name or f"def {name}(" in (REPO / "test" / path).read_text(), test


def test_bad_arguments_are_refused_naming_the_option(tmp_path: Path) -> None:
    result = call_main("mavts_controller.tools.mutation", "--jobs", "0")
    assert result.returncode == 2 and "--jobs must be >= 1" in result.stderr
    result = call_main("mavts_controller.tools.mutation", "--update")
    assert result.returncode == 2 and "--update needs --json" in result.stderr
    result = call_main("mavts_controller.tools.mutation", "--modules", "no_such_module")
    assert result.returncode == 2 and "no_such_module" in result.stderr
    result = run_module("mavts_controller.tools.mutation", "--list")
    assert result.returncode == 0 and "decision: mavts_controller/decision.py <- test_decision.py" in result.stdout


def test_the_equivalents_of_the_doc_are_the_survivors_of_the_measured_run() -> None:
    """Every mutant ``docs/mutation.md`` calls equivalent survived the run ``docs/results/mutation.json``
    holds (a name that no longer survives, or no longer exists, is a stale line), and every survivor of
    that run is counted as equivalent exactly when the doc gives its reason."""
    import json

    equivalents = mutation.read_equivalents(mutation.EQUIVALENTS_DOC)
    report = json.loads((REPO / "docs" / "results" / "mutation.json").read_text(encoding="utf-8"))
    measured = {name: m for name, m in report["modules"].items()}
    undetected = {s["name"]: s for m in measured.values() for s in m["survivors"]}
    prefixes = tuple(p.removesuffix("*") for name in measured for p in mutation.mutant_patterns(TARGETS[name]))
    modules = {f.removesuffix(".py").replace("/", ".") for name in measured for f in TARGETS[name].files}
    in_measured = [n for n in equivalents if n.rsplit(".", 1)[0] in modules or n.startswith(prefixes)]
    stale = [n for n in in_measured if n not in undetected]
    assert not stale, f"listed as equivalent but not a survivor of the measured run: {stale}"
    for name, survivor in undetected.items():
        assert (survivor["status"] == "equivalent") == (name in equivalents), name
        assert survivor["reason"] == equivalents.get(name), name


ORDER_TESTS = """
def test_slow(): pass
def test_unrecorded(): pass
def test_fast(): pass
def test_medium(): pass
"""


@pytest.mark.parametrize("mutant, expected", [
    ("toy.x_f__mutmut_1", ["test_fast", "test_medium", "test_slow", "test_unrecorded"]),
    ("stats", ["test_slow", "test_unrecorded", "test_fast", "test_medium"]),  # mutmut's coverage pass: file order
])
def test_a_mutants_tests_run_fastest_first(pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch,
                                           mutant: str, expected: list[str]) -> None:
    """``support.mutation_order`` sorts a mutant's tests by mutmut's recorded durations, unrecorded ones last."""
    import json

    pytester.makepyfile(test_order=ORDER_TESTS)
    durations = {"test_order.py::test_slow": 2.0, "test_order.py::test_fast": 0.01, "test_order.py::test_medium": 0.5}
    (pytester.path / "mutmut-stats.json").write_text(json.dumps({"duration_by_test": durations}), encoding="utf-8")
    monkeypatch.setenv("MUTANT_UNDER_TEST", mutant)
    result = pytester.runpytest_inprocess("-p", "support.mutation_order", "-v", "-p", "no:cacheprovider")
    ran = [line.split("::")[1].split()[0] for line in result.outlines if "::test_" in line and "PASSED" in line]
    assert ran == expected


def test_the_survivors_kept_in_the_score_are_survivors_of_the_measured_run() -> None:
    """Every ``* `NAME`: reason`` line of docs/mutation.md names a mutant that survived the run the JSON holds
    (and is counted as not killed there), so the list cannot go stale."""
    import json
    import re

    kept = re.findall(r"^\* `([^`]+__mutmut_\d+)`: \S", mutation.EQUIVALENTS_DOC.read_text(encoding="utf-8"), re.M)
    assert kept, "the doc lists no kept survivors"
    report = json.loads((REPO / "docs" / "results" / "mutation.json").read_text(encoding="utf-8"))
    status = {s["name"]: s["status"] for m in report["modules"].values() for s in m["survivors"]}
    assert {name: status.get(name) for name in kept} == {name: "survived" for name in kept}
