"""Packaging of mavts_plant (ament_python): everything is declared in setup.cfg beside this file."""
from setuptools import setup

setup()
