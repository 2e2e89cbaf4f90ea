"""Packaging of mavts_plant (ament_python).

Console scripts land in ``lib/mavts_plant`` (see setup.cfg) so ``ros2 run mavts_plant <exe>`` finds them.
"""
from setuptools import find_packages, setup

PACKAGE_NAME = "mavts_plant"

# Executables: name -> module:function.
CONSOLE_SCRIPTS = [
    "plant = mavts_plant.nodes.plant_node:main",
    "sim = mavts_plant.study.sim_cli:main",
]

setup(
    name=PACKAGE_NAME,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE_NAME: ['scenarios/*.yaml']},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE_NAME]),
        ("share/" + PACKAGE_NAME, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="MAVTS developers",
    maintainer_email="mavts@example.com",
    description='Simulated MAVTS plant (load + quadrotors, ROS-free core), offline study (simulator, campaign, comparison) and the plant node.',
    license="Apache-2.0",
    entry_points={"console_scripts": CONSOLE_SCRIPTS},
)
