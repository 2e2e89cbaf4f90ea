"""Packaging of mavts_controller (ament_python): everything is declared in setup.cfg beside this file."""
from setuptools import setup

setup()
