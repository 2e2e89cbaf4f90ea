"""Packaging of mavts_controller (ament_python).

Console scripts land in ``lib/mavts_controller`` (see setup.cfg) so ``ros2 run mavts_controller <exe>`` finds them.
"""
from setuptools import find_packages, setup

PACKAGE_NAME = "mavts_controller"

# Executables: name -> module:function.
CONSOLE_SCRIPTS = [
    "decision = mavts_controller.nodes.decision_node:main",
    "controller = mavts_controller.nodes.controller_node:main",
]

setup(
    name=PACKAGE_NAME,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE_NAME: ['airframes/*.yaml']},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE_NAME]),
        ("share/" + PACKAGE_NAME, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="MAVTS developers",
    maintainer_email="mavts@example.com",
    description='Control core (hierarchical tube-based MPC, ROS-free) and the Decision and Controller nodes of MAVTS.',
    license="Apache-2.0",
    entry_points={"console_scripts": CONSOLE_SCRIPTS},
)
