"""Packaging of mavts_swarmlink (ament_python): everything is declared in setup.cfg beside this file."""
from setuptools import setup

setup()
