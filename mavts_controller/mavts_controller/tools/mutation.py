"""Mutation score of the safety-critical code: ``scripts/mavts mutation [--modules ...] [--json FILE]``.

Runs mutmut (pinned in ``requirements/constraints.txt``) on each module of
:data:`TARGETS` with the ROS-free tests that cover it, one module at a time,
and prints per module and overall the share of mutants the tests kill, next
to :data:`TARGET_PERCENT`, then every surviving mutant (file, line, diff).

mutmut imports the code from its copy of the sources, named by the path under
the directory it runs in, so every module runs in a staging directory
(``.cache/mutation/<module>``) holding one symlink per package to the inner
package folder (``mavts_controller -> REPO/mavts_controller/mavts_controller``)
and one to ``test/``: module names then match the installed ones. In mutmut's
copy ``<pkg>/<pkg>`` links to ``<pkg>``, so a test that opens a file by its
place in the tree (``REPO/mavts_plant/mavts_plant/scenarios/paper.yaml``), or
starts a child with the tree's ``PYTHONPATH``, finds the mutated copy. The pytest
settings are those of ``pytest.ini`` without its ``pythonpath`` (mutmut puts
its copy first on ``sys.path``); ``PYTHONPATH`` is cleared so that neither the
source tree nor the ``ros2_ws`` install can shadow the mutated copy.

Counting: a mutant is *killed* when a test fails, errors or times out on it;
*survived* when every covering test passes; *no tests* when no selected test
reaches its function (counted as not killed). A survivor listed in
``docs/mutation.md`` as equivalent (a line ``- `NAME`: reason``) is shown as
such and left out of the denominator. The score is killed / (mutants -
equivalent), in percent.

``--json FILE`` writes ``{"figures": {"mutation_score_percent": {"value",
"unit", "target"}, ...}, "modules": {...}}``, after every module; with ``--update`` the modules of
this run replace their entries in an existing FILE and the overall figures
are recomputed over all its modules (so the modules can run one at a time).
Each module's ``cpu_s`` is the CPU time of mutmut and its test processes,
``wall_s`` the elapsed time and ``load_average_1min_before`` the machine's
load when it started; ``mutation_wall_s`` is the sum of the modules' wall times (the
run's length when they ran in one run), and on a quiet 2-core machine with ``--jobs 2``
the run takes about ``cpu_s / 2``, the figure ``mutation_projected_quiet_2core_s``.
"""
from __future__ import annotations

import argparse
import importlib.metadata
import json
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import time
from configparser import ConfigParser
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mavts_controller.tools.mutation_targets import REPO, TARGETS, MutationTarget

TARGET_PERCENT = 85.0
EQUIVALENTS_DOC = REPO / "docs" / "mutation.md"
STAGING_ROOT = REPO / ".cache" / "mutation"
RUN_TIMEOUT_S = 3600.0
DIFF_HELPER = Path(__file__).with_name("mutation_diff.py")
# mutmut's exit codes (mutmut.stats.status_by_exit_code) grouped into the three outcomes counted here.
KILLED_CODES = {1, 3, 36, 37, -24, 24, 152, 255, -11, -9}
SURVIVED_CODES = {0}
NO_TESTS_CODES = {5, 33}
EQUIVALENT_LINE = re.compile(r"^- `(?P<name>[^`]+__mutmut_\d+)`: (?P<reason>\S.*)$", re.M)


@dataclass
class Sources:
    """Where the code and the tests come from: package name -> package folder, and the tests folder."""

    packages: dict[str, Path]
    tests: Path
    pytest_ini: Path | None = None
    equivalents: dict[str, str] = field(default_factory=dict)


def repo_sources() -> Sources:
    """The project's packages and ``test/``, with the equivalent mutants of ``docs/mutation.md``."""
    names = ("mavts_controller", "mavts_plant", "mavts_swarmlink", "mavts_bringup")
    packages = {name: REPO / name / name for name in names}
    return Sources(packages, REPO / "test", REPO / "pytest.ini", read_equivalents(EQUIVALENTS_DOC))


def read_equivalents(doc: Path) -> dict[str, str]:
    """Mutant name -> reason, from the ``- `NAME`: reason`` lines of ``doc`` (empty when it does not exist)."""
    if not doc.is_file():
        return {}
    return {m.group("name"): m.group("reason") for m in EQUIVALENT_LINE.finditer(doc.read_text(encoding="utf-8"))}


def mutant_patterns(target: MutationTarget) -> list[str]:
    """mutmut's name globs for the functions of ``target`` (empty: every mutant of its files)."""
    patterns = []
    for path, functions in target.functions.items():
        module = path.removesuffix(".py").replace("/", ".")
        for function in functions:
            cls, _, method = function.rpartition(".")
            mangled = f"x\u01c1{cls}\u01c1{method}" if cls else f"x_{method}"
            patterns.append(f"{module}.{mangled}__mutmut_*")
    return patterns


def _pytest_section(pytest_ini: Path | None) -> str:
    """``[tool:pytest]`` with the settings of ``pytest_ini`` except the paths mutmut sets itself."""
    lines = ["[tool:pytest]"]
    if pytest_ini is not None:
        ini = ConfigParser(interpolation=None)
        ini.read(pytest_ini, encoding="utf-8")
        for key, value in ini["pytest"].items():
            if key not in ("pythonpath", "testpaths"):
                lines.append(f"{key} = {value}".replace("\n", "\n    "))
    return "\n".join(lines) + "\n"


def stage(target: MutationTarget, sources: Sources, staging: Path) -> None:
    """Fill ``staging`` with the package and test symlinks and mutmut's ``setup.cfg`` for ``target``."""
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir(parents=True)
    for name, folder in sources.packages.items():
        (staging / name).symlink_to(folder, target_is_directory=True)
    (staging / "test").symlink_to(sources.tests, target_is_directory=True)
    # Tests that open files by their place in the tree (REPO/<pkg>/<pkg>/scenarios/...) find them in
    # mutmut's copy through <pkg>/<pkg> -> <pkg>; mutmut fills the folders and skips what exists.
    for name in sources.packages:
        (staging / "mutants" / name).mkdir(parents=True)
        (staging / "mutants" / name / name).symlink_to(".", target_is_directory=True)

    def listing(key: str, values: list[str]) -> str:
        return f"{key} =\n" + "".join(f"    {v}\n" for v in values)

    # Without the unraisable-exception plugin: at the end of every mutant's pytest session it runs
    # gc.collect() repeatedly over a heap holding numpy and CasADi, which took most of a fast mutant's time.
    pytest_args = ["-p", "no:cacheprovider", "-p", "no:unraisableexception", "-x", "-q",
                   "-m", "not slow and not ros and not vcan"]
    config = ("[mutmut]\n" + listing("source_paths", list(sources.packages))
              + listing("only_mutate", list(target.files))
              + listing("pytest_add_cli_args_test_selection", [f"test/{t}" for t in target.tests])
              + listing("pytest_add_cli_args", pytest_args)
              + "track_dependencies = false\nuse_git_change_detection = false\n\n"
              + _pytest_section(sources.pytest_ini))
    (staging / "setup.cfg").write_text(config, encoding="utf-8")


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_mutmut(target: MutationTarget, staging: Path, jobs: int) -> tuple[float, float]:
    """Run ``mutmut run`` in ``staging``; (wall s, CPU s). RuntimeError with the log's tail on failure."""
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    command = [sys.executable, "-m", "mutmut", "run", "--max-children", str(jobs), *mutant_patterns(target)]
    log = staging / "mutmut.log"
    cpu0, t0 = _children_cpu_s(), time.monotonic()
    with open(log, "w", encoding="utf-8") as out:
        # a session of its own: on a timeout or Ctrl-C mutmut and the test processes it forked end together
        process = subprocess.Popen(command, cwd=staging, env=env, stdout=out, stderr=subprocess.STDOUT,
                                   start_new_session=True)
        try:
            code = process.wait(timeout=RUN_TIMEOUT_S)
        except BaseException:
            os.killpg(process.pid, signal.SIGTERM)
            process.wait(timeout=30)
            raise
    wall_s, cpu_s = time.monotonic() - t0, _children_cpu_s() - cpu0
    if code != 0:
        tail = log.read_text(encoding="utf-8", errors="replace").replace("\r", "\n").splitlines()[-25:]
        raise RuntimeError(f"mutmut failed on module '{target.name}' (exit {code}); log {log}:\n"
                           + "\n".join(tail))
    return wall_s, cpu_s


def _status(code: int | None) -> str:
    if code in KILLED_CODES:
        return "killed"
    if code in SURVIVED_CODES:
        return "survived"
    if code in NO_TESTS_CODES:
        return "no tests"
    return "not checked" if code is None else f"suspicious (exit {code})"


def _diffs(staging: Path, path: str, names: list[str]) -> dict[str, str]:
    """Mutant name -> its diff, from mutmut's own diff in a helper run inside ``staging``."""
    if not names:
        return {}
    result = subprocess.run([sys.executable, str(DIFF_HELPER), path, *names], cwd=staging,
                            capture_output=True, text=True, timeout=600, check=True)
    return json.loads(result.stdout)


def collect(target: MutationTarget, sources: Sources, staging: Path) -> dict[str, Any]:
    """Counts and survivors of ``target`` from the ``.meta`` files mutmut wrote in ``staging/mutants``."""
    patterns = [re.compile(re.escape(p).replace(r"\*", ".*") + "$") for p in mutant_patterns(target)]
    counts = {"killed": 0, "survived": 0, "no tests": 0, "equivalent": 0, "other": 0}
    survivors = []
    for path in target.files:
        meta_path = staging / "mutants" / (path + ".meta")
        if not meta_path.is_file():
            raise RuntimeError(f"mutmut wrote no results for {path} (expected {meta_path})")
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        codes = {k: v for k, v in meta["exit_code_by_key"].items() if not patterns or any(p.match(k) for p in patterns)}
        undetected = [k for k, v in codes.items() if _status(v) in ("survived", "no tests")]
        diffs = _diffs(staging, path, undetected)
        package, _, rest = path.partition("/")
        real_file = sources.packages[package] / rest
        shown_file = os.path.relpath(real_file, REPO) if real_file.is_relative_to(REPO) else str(real_file)
        for name, code in sorted(codes.items()):
            status = _status(code)
            if status in ("survived", "no tests") and name in sources.equivalents:
                status = "equivalent"
            counts[status if status in counts else "other"] += 1
            if status in ("survived", "no tests", "equivalent") or status not in counts:
                survivors.append({"name": name, "status": status, "file": shown_file,
                                  "line": meta["source_span_by_key"].get(name, [None])[0],
                                  "diff": diffs.get(name, ""), "reason": sources.equivalents.get(name)})
    total = sum(counts.values())
    scored = total - counts["equivalent"]
    return {"files": list(target.files), "tests": list(target.tests), "mutants": total, **counts,
            "score_percent": 100.0 * counts["killed"] / scored if scored else None, "survivors": survivors}


def run_target(target: MutationTarget, sources: Sources, staging: Path, jobs: int) -> dict[str, Any]:
    """Stage, mutate and count one module; the module's entry of the report."""
    load_before = os.getloadavg()[0]
    stage(target, sources, staging)
    wall_s, cpu_s = run_mutmut(target, staging, jobs)
    report = collect(target, sources, staging)
    report.update(wall_s=wall_s, cpu_s=cpu_s, jobs=jobs, load_average_1min_before=load_before)
    return report


def summary(modules: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The report of ``modules``: overall and per-module figures next to the target."""
    killed = sum(m["killed"] for m in modules.values())
    scored = sum(m["mutants"] - m["equivalent"] for m in modules.values())
    target = f">= {TARGET_PERCENT:g}"
    figures = {"mutation_score_percent": {"value": 100.0 * killed / scored if scored else None,
                                          "unit": "%", "target": target}}
    for name, m in modules.items():
        figures[f"mutation_score_{name}_percent"] = {"value": m["score_percent"], "unit": "%", "target": target}
    cpu_s = sum(m["cpu_s"] for m in modules.values())
    figures["mutation_wall_s"] = {"value": sum(m["wall_s"] for m in modules.values()), "unit": "s",
                                  "target": "<= 1200 (all modules in one run, --jobs 2)"}
    figures["mutation_projected_quiet_2core_s"] = {"value": cpu_s / 2.0, "unit": "s", "target": "<= 1200"}
    return {"figures": figures, "mutmut_version": importlib.metadata.version("mutmut"),
            "mutants": sum(m["mutants"] for m in modules.values()), "killed": killed, "modules": modules}


def print_report(report: dict[str, Any]) -> None:
    """Per-module and overall scores next to the target, then every mutant not killed."""
    print(f"{'module':<22} {'mutants':>7} {'killed':>6} {'surv.':>5} {'no t.':>5} {'equiv':>5} "
          f"{'score %':>7} {'wall s':>7} {'cpu s':>7}")
    for name, m in report["modules"].items():
        score = "-" if m["score_percent"] is None else f"{m['score_percent']:.1f}"
        print(f"{name:<22} {m['mutants']:>7} {m['killed']:>6} {m['survived']:>5} {m['no tests']:>5} "
              f"{m['equivalent']:>5} {score:>7} {m['wall_s']:>7.0f} {m['cpu_s']:>7.0f}")
    for key, fig in report["figures"].items():
        value = "-" if fig["value"] is None else f"{fig['value']:.1f}"
        print(f"{key}: {value} {fig['unit']} (target {fig['target']})")
    for name, m in report["modules"].items():
        for s in m["survivors"]:
            print(f"\n[{name}] {s['status']}: {s['file']}:{s['line']} {s['name']}"
                  + (f" ({s['reason']})" if s["reason"] else ""))
            print(s["diff"])


def main(argv: list[str] | None = None) -> int:
    """CLI entry point (see module docstring)."""
    parser = argparse.ArgumentParser(prog="mavts mutation", description=__doc__.splitlines()[0])
    parser.add_argument("--modules", nargs="+", choices=list(TARGETS), metavar="MODULE",
                        help=f"modules to mutate (default: all): {', '.join(TARGETS)}")
    parser.add_argument("--json", metavar="FILE", type=Path, help="write the report as JSON")
    parser.add_argument("--update", action="store_true",
                        help="merge this run's modules into an existing --json FILE")
    parser.add_argument("--jobs", type=int, default=1, help="mutants tested in parallel (default 1)")
    parser.add_argument("--list", action="store_true", help="print the modules, files and tests, and exit")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error(f"--jobs must be >= 1, got {args.jobs}")
    if args.update and not args.json:
        parser.error("--update needs --json FILE")
    names = args.modules or list(TARGETS)
    if args.list:
        for name in names:
            print(f"{name}: {', '.join(TARGETS[name].files)} <- {', '.join(TARGETS[name].tests)}")
        return 0
    sources = repo_sources()
    modules: dict[str, dict[str, Any]] = {}
    if args.update and args.json.is_file():
        modules = json.loads(args.json.read_text(encoding="utf-8"))["modules"]
    for name in names:
        print(f"mutating {name} ...", file=sys.stderr, flush=True)
        try:
            modules[name] = run_target(TARGETS[name], sources, STAGING_ROOT / name, args.jobs)
        except RuntimeError as error:
            print(f"error: {error}", file=sys.stderr)
            return 1
        if args.json:  # after every module: an interrupted run keeps the modules it finished
            write_report(args.json, summary(modules))
    print_report(summary(modules))
    return 0


def write_report(path: Path, report: dict[str, Any]) -> None:
    """``report`` as JSON in ``path``, replaced whole (a reader never sees half a file)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".partial")
    partial.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
    partial.replace(path)


if __name__ == "__main__":
    raise SystemExit(main())
