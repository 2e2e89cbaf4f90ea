"""Packaging of mavts_bringup (ament_python).

Console scripts land in ``lib/mavts_bringup`` (see setup.cfg) so ``ros2 run mavts_bringup <exe>`` finds them;
the launch file goes to ``share/mavts_bringup/launch`` for ``ros2 launch mavts_bringup hil.launch.py``.
"""
from setuptools import find_packages, setup

PACKAGE_NAME = "mavts_bringup"

# The fault harness's CAN injector as a python-can interface (can_interface:=mavts_faulty).
CAN_INTERFACES = ["mavts_faulty = mavts_bringup.faults.can_interface:FaultyVirtualBus"]

# Executables: name -> module:function.
CONSOLE_SCRIPTS = [
    "operator = mavts_bringup.nodes.operator_node:main",
    "recorder = mavts_bringup.nodes.recorder_node:main",
    "hil = mavts_bringup.hil_cli:main",
]

setup(
    name=PACKAGE_NAME,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE_NAME]),
        ("share/" + PACKAGE_NAME, ["package.xml"]),
        ("share/" + PACKAGE_NAME + "/launch", ["launch/hil.launch.py"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="MAVTS developers",
    maintainer_email="mavts@example.com",
    description="The MAVTS HIL system brought up: graph table, launch file, operator and recorder nodes, "
                "real-time scheduling, HIL metrics and plots.",
    license="Apache-2.0",
    entry_points={"console_scripts": CONSOLE_SCRIPTS, "can.interface": CAN_INTERFACES},
)
