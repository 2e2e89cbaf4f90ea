"""``python -m mavts_bringup.faults``: the fault table (see :mod:`mavts_bringup.faults.cli`)."""
from mavts_bringup.faults.cli import main

raise SystemExit(main())
