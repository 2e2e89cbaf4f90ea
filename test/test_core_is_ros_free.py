"""The cores never import rclpy or a message package (only *node* and conversions modules may)."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGES = ("mavts_controller", "mavts_plant", "mavts_swarmlink")
ROS_ALLOWED = ("node", "conversions")

PROBE = """
import importlib, sys
bad = []
for name in sys.argv[1:]:
    importlib.import_module(name)
    leaked = sorted(m for m in sys.modules if m == "rclpy" or m.startswith("rclpy.") or m.split(".")[0].endswith("_msgs")
                    or m.split(".")[0] in ("rcl_interfaces", "builtin_interfaces"))
    if leaked:
        bad.append(f"{name} -> {leaked[:3]}")
        break
print("\\n".join(bad))
"""


def core_modules(package: str) -> list[str]:
    root = REPO / package / package
    return sorted(f"{package}.{path.stem}" for path in root.glob("*.py")
                  if path.stem != "__init__" and not any(word in path.stem for word in ROS_ALLOWED))


@pytest.mark.parametrize("package", PACKAGES)
def test_core_modules_import_no_ros(package: str) -> None:
    modules = core_modules(package)
    assert modules, f"no core modules found in {package}"
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": ":".join(str(REPO / p) for p in PACKAGES)}
    result = subprocess.run([sys.executable, "-c", PROBE, *modules], capture_output=True, text=True, env=env,
                            timeout=300, cwd=REPO)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.strip() == "", f"core modules pulled in ROS: {result.stdout}"


def test_the_probe_would_catch_a_leak() -> None:
    """The check itself can fail: a node module does import rclpy."""
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": ":".join(str(REPO / p) for p in PACKAGES)}
    result = subprocess.run([sys.executable, "-c", PROBE, "mavts_controller.node_params"], capture_output=True,
                            text=True, env=env, timeout=300, cwd=REPO)
    assert result.returncode == 0 and "mavts_controller.node_params -> [" in result.stdout
