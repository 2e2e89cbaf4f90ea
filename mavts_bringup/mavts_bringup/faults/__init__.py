"""Fault injection: the fault table of MAVTS, each row an injection with its behaviour checked from what the
system published or recorded (``scripts/mavts faults``, ``docs/faults.md``).

``model`` holds the row and result types, ``table`` the registry of every row, ``cli`` the command; the rows live
in one module per kind of injection (``can_faults``, ``hil_faults``, ``sim_faults``, ``vehicle_faults``).
"""
