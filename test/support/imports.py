"""What a module imports, read from its source with ``ast``: the layering rules and the ``ros`` marker use it.

Every import statement counts, wherever it stands (module level, inside a function, under ``TYPE_CHECKING``),
so an import that only runs in one code path still shows.
"""
from __future__ import annotations

import ast
import functools
from pathlib import Path

from support.project import FALLBACK_PACKAGE, PYTHON_PACKAGES, REPO, TEST_DIR, package_modules

ROS_ROOTS = ("rclpy", "rcl_interfaces", "builtin_interfaces", "launch", "launch_ros")
"""Top-level ROS packages (message and service packages are recognised by their ``_msgs``/``_srvs`` suffix)."""


def is_ros_import(name: str) -> bool:
    """True when the dotted module ``name`` belongs to ROS (rclpy, launch, a message or service package)."""
    root = name.split(".")[0]
    return root in ROS_ROOTS or root.endswith("_msgs") or root.endswith("_srvs")


@functools.lru_cache(maxsize=None)
def parsed(path: Path) -> ast.Module:
    """The syntax tree of ``path``, read once per test session (sources do not change during a run)."""
    return ast.parse(path.read_text(), filename=str(path))


def imported_names(path: Path, module: str) -> list[str]:
    """Every module name an import statement in ``path`` names (``from a import b`` gives ``a`` and ``a.b``)."""
    tree = parsed(path)
    is_package = path.name == "__init__.py"
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                anchor = module.split(".") if is_package else module.split(".")[:-1]
                anchor = anchor[:len(anchor) - (node.level - 1)]
                base = ".".join(anchor + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            names.append(base)
            names += [f"{base}.{alias.name}" for alias in node.names]
    return names


def project_modules() -> dict[str, Path]:
    """Dotted name -> file of every module of the four ament_python packages."""
    modules: dict[str, Path] = {}
    for package in PYTHON_PACKAGES:
        modules.update(package_modules(package))
    return modules


def helper_modules() -> dict[str, Path]:
    """Dotted name -> file of the modules a test imports besides the packages: ``ros_harness``, ``support.*``."""
    modules = {"ros_harness": TEST_DIR / "ros_harness.py"}
    for path in sorted((TEST_DIR / "support").glob("*.py")):
        modules["support" if path.stem == "__init__" else f"support.{path.stem}"] = path
    return modules


def import_graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> modules of ``modules`` it imports (a name that is not a module resolves to its package)."""
    graph: dict[str, set[str]] = {}
    for module, path in modules.items():
        graph[module] = {target for target in (resolve(name, modules) for name in imported_names(path, module))
                         if target and target != module}
    return graph


def resolve(name: str, modules: dict[str, Path]) -> str:
    """The longest prefix of the dotted ``name`` that is one of ``modules`` ("" when none is)."""
    while name and name not in modules:
        name = name.rpartition(".")[0]
    return name


def ros_dependent(modules: dict[str, Path]) -> set[str]:
    """The modules of ``modules`` that import ROS, directly or through other modules of ``modules``."""
    graph = import_graph(modules)
    dependent = {m for m, path in modules.items() if any(is_ros_import(n) for n in imported_names(path, m))}
    grew = True
    while grew:
        more = {m for m, targets in graph.items() if m not in dependent and targets & dependent}
        dependent |= more
        grew = bool(more)
    return dependent


@functools.lru_cache(maxsize=1)
def _known_modules() -> tuple[dict[str, Path], frozenset[str]]:
    modules = {**project_modules(), **package_modules(FALLBACK_PACKAGE, REPO / "tools" / "ros2_fallback"),
               **helper_modules()}
    return modules, frozenset(ros_dependent(modules))


def imports_ros(path: Path) -> list[str]:
    """The imports of the file ``path`` (a test module) that bring ROS in, directly or through a module we know."""
    modules, dependent = _known_modules()
    return sorted({name for name in imported_names(path, path.stem)
                   if is_ros_import(name) or resolve(name, modules) in dependent})
