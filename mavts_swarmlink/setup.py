"""Packaging of mavts_swarmlink (ament_python).

Console scripts land in ``lib/mavts_swarmlink`` (see setup.cfg) so ``ros2 run mavts_swarmlink <exe>`` finds them.
"""
from setuptools import find_packages, setup

PACKAGE_NAME = "mavts_swarmlink"

# Executables: name -> module:function.
CONSOLE_SCRIPTS = [
    "swarmlink = mavts_swarmlink.nodes.swarmlink_node:main",
    "vehicle_bridge = mavts_swarmlink.nodes.vehicle_bridge_node:main",
    "swarmlink_hil = mavts_swarmlink.nodes.swarmlink_hil_node:main",
]

setup(
    name=PACKAGE_NAME,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE_NAME: ['dbc/*.dbc']},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE_NAME]),
        ("share/" + PACKAGE_NAME, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="MAVTS developers",
    maintainer_email="mavts@example.com",
    description='Swarmlink: the one-to-many CAN protocol of MAVTS (ROS-free codec on python-can and cantools), the Swarmlink node and the vehicle-side bridge.',
    license="Apache-2.0",
    entry_points={"console_scripts": CONSOLE_SCRIPTS},
)
