"""``python -m mavts_ros2_fallback`` is ``ros2``."""
from mavts_ros2_fallback.cli import main

raise SystemExit(main())
