"""The array types of the model's signatures.

The component functions (flow, torque motor, actuator, linkage, load) take a scalar or an array of
any shape and answer in kind (numpy broadcasting), so that one function serves a single state, a
whole run's samples and a static curve's grid.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
Real = float | FloatArray  # a scalar or an array of them, SI
