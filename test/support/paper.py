"""The paper's study figures that tests compare against, written down independently of the code under test."""
from __future__ import annotations

import math

import numpy as np
from mavts_controller.so3 import exp_so3

PAPER_GOAL_ROTATION = exp_so3(-0.6 * np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0))
"""Goal attitude of Section 5.1.1: exp(-0.6 (1/sqrt2, 1/sqrt2, 0)^); e3' R e3 = cos 0.6 = 0.825 (in the tilt band)."""
