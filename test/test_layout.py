"""The layering rules, checked on the source tree by path.

1. Outside ``nodes/`` folders (and the bring-up package, which is ROS throughout), no module imports rclpy or a
   message package, at module level, inside a function or under ``TYPE_CHECKING``; nor does it import a
   ``nodes`` module or the bring-up (which would pull ROS in behind its back).
2. No import cycle between the project's modules, counting every import statement wherever it stands.
3. No node module (one that defines an rclpy ``Node`` subclass) imports another node module. Composition
   executables (``swarmlink_hil``) define no node of their own and may import several.

The checks read the code with ``ast``; each has a test that feeds it a violation, so a checker that stopped
finding anything would fail here too.
"""
from __future__ import annotations

import ast
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from support.imports import ROS_ROOTS, import_graph, imported_names, is_ros_import, parsed, project_modules
from support.project import PYTHON_PACKAGES, REPO, ROS_SIDE_PACKAGES, source_pythonpath

PROJECT_ROOTS = PYTHON_PACKAGES


def is_ros_side(module: str) -> bool:
    parts = module.split(".")
    return parts[0] in ROS_SIDE_PACKAGES or "nodes" in parts


def layering_violations(modules: dict[str, Path]) -> list[str]:
    found = []
    for module, path in modules.items():
        if is_ros_side(module):
            continue
        for name in imported_names(path, module):
            if is_ros_import(name):
                found.append(f"{module} imports {name}")
            elif name.split(".")[0] in PROJECT_ROOTS and is_ros_side(name):
                found.append(f"{module} imports the ROS-side module {name}")
    return sorted(set(found))


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10 * len(graph) + 100))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def defines_node(path: Path) -> bool:
    for node in ast.walk(parsed(path)):
        if isinstance(node, ast.ClassDef):
            for base in node.bases:
                if (isinstance(base, ast.Name) and base.id == "Node") or \
                        (isinstance(base, ast.Attribute) and base.attr == "Node"):
                    return True
    return False


def node_to_node_imports(modules: dict[str, Path]) -> list[str]:
    node_modules = {m for m, p in modules.items() if defines_node(p)}
    graph = import_graph(modules)
    return sorted(f"{m} imports {t}" for m in node_modules for t in graph[m] if t in node_modules)


# ----------------------------------------------------------------------------- the rules on the tree

def test_modules_outside_nodes_folders_never_import_ros() -> None:
    modules = project_modules()
    core = [m for m in modules if not is_ros_side(m)]
    assert len(core) > 60, f"expected the cores' modules, found {len(core)}"
    assert layering_violations(modules) == []


def test_core_modules_import_no_ros_at_run_time() -> None:
    """Importing every core module pulls no ROS module into ``sys.modules`` (transitive imports included)."""
    core = sorted(m for m in project_modules() if not is_ros_side(m))
    probe = ("import importlib, sys\n"
             "for name in sys.argv[1:]:\n"
             "    importlib.import_module(name)\n"
             f"roots = {ROS_ROOTS!r}\n"
             "print(sorted(m for m in sys.modules if m.split('.')[0] in roots or m.split('.')[0].endswith('_msgs')))\n")
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": source_pythonpath()}
    result = subprocess.run([sys.executable, "-c", probe, *core], capture_output=True, text=True, env=env,
                            timeout=300, cwd=REPO)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.strip() == "[]", f"core modules pulled in ROS: {result.stdout}"


def test_no_import_cycles_between_project_modules() -> None:
    graph = import_graph(project_modules())
    assert sum(len(targets) for targets in graph.values()) > 200, "the import graph looks empty"
    assert cycles(graph) == []


def test_no_node_module_imports_another() -> None:
    modules = project_modules()
    assert sum(defines_node(p) for p in modules.values()) >= 7, "expected the MAVTS nodes"
    assert node_to_node_imports(modules) == []


# ----------------------------------------------------------------------------- the checkers can fail

MODULE_HEADER = "# module "


def _write(root: Path, tree: str) -> dict[str, Path]:
    """Write the modules of ``tree`` under ``root``: each starts with a line ``# module dotted.name``."""
    modules: dict[str, list[str]] = {}
    for line in textwrap.dedent(tree).strip().splitlines():
        if line.startswith(MODULE_HEADER):
            current = modules.setdefault(line[len(MODULE_HEADER):].strip(), [])
        else:
            current.append(line)
    paths = {}
    for name, lines in modules.items():
        path = root / (name.replace(".", "/") + ".py")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text("\n".join(lines) + "\n")
        paths[name] = path
    return paths


def test_the_layering_check_finds_ros_in_a_function_and_under_type_checking(tmp_path: Path) -> None:
    modules = _write(tmp_path, """
        # module mavts_plant.core_a
        def f():
            import rclpy
        # module mavts_plant.core_b
        from typing import TYPE_CHECKING
        if TYPE_CHECKING:
            from mavts_msgs.msg import LoadState
        # module mavts_plant.core_c
        from mavts_plant.nodes import plant_node
        # module mavts_plant.nodes.plant_node
        import rclpy
        # module mavts_plant.clean
        import numpy
        """)
    assert layering_violations(modules) == [
        "mavts_plant.core_a imports rclpy",
        "mavts_plant.core_b imports mavts_msgs.msg",
        "mavts_plant.core_b imports mavts_msgs.msg.LoadState",
        "mavts_plant.core_c imports the ROS-side module mavts_plant.nodes",
        "mavts_plant.core_c imports the ROS-side module mavts_plant.nodes.plant_node",
    ]


def test_the_cycle_check_finds_a_cycle_through_a_function_level_import(tmp_path: Path) -> None:
    modules = _write(tmp_path, """
        # module mavts_controller.a
        from mavts_controller.b import x
        # module mavts_controller.b
        def x():
            from mavts_controller import c
        # module mavts_controller.c
        from typing import TYPE_CHECKING
        if TYPE_CHECKING:
            from mavts_controller.a import y
        # module mavts_controller.d
        from mavts_controller.a import y
        """)
    assert cycles(import_graph(modules)) == [["mavts_controller.a", "mavts_controller.b", "mavts_controller.c"]]


def test_the_node_check_finds_a_node_importing_a_node(tmp_path: Path) -> None:
    modules = _write(tmp_path, """
        # module mavts_swarmlink.nodes.one
        from rclpy.node import Node
        class One(Node):
            pass
        # module mavts_swarmlink.nodes.two
        import rclpy.node
        from mavts_swarmlink.nodes.one import One
        class Two(rclpy.node.Node):
            pass
        # module mavts_swarmlink.nodes.both
        from mavts_swarmlink.nodes.one import One
        from mavts_swarmlink.nodes.two import Two
        """)
    assert node_to_node_imports(modules) == ["mavts_swarmlink.nodes.two imports mavts_swarmlink.nodes.one"]


@pytest.mark.parametrize("package", PYTHON_PACKAGES)
def test_every_package_and_subpackage_says_what_it_offers(package: str) -> None:
    for path in sorted((REPO / package / package).rglob("__init__.py")):
        doc = ast.get_docstring(ast.parse(path.read_text()))
        assert doc and len(doc) > 40, f"{path.relative_to(REPO)} has no docstring saying what it offers"
