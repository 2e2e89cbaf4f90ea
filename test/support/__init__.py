"""Test helpers shared by the suite.

``project`` (paths, child environments, ``python -m`` runs), ``processes`` (installed executables, helper
processes with a ready handshake, process-group stops), ``imports`` (what a module imports, for the layering
rules and the ``ros`` marker), ``paper`` (the paper's figures the tests compare against); the scripts here are
helper processes the tests start.
"""
