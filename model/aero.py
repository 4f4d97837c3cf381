"""Aerodynamic load on the butterfly plate, Eqs. 11-12.

The paper measured the torque M on the plate shaft, carried it to the piston through the linkage
(virtual work: ``F dy = M dtheta``) and fitted the piston force as a sum of three sines of the
opening in degrees. The fit is meaningful over the measured range only: F(0) = -8.0 N is an
extrapolation.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .linkage import dy_dtheta
from .types import Real

if TYPE_CHECKING:
    from .params import ServoParams

RAD2DEG = 180.0 / np.pi


def load_force(theta: Real, p: ServoParams) -> Real:
    r"""Load force F (N) on the piston at plate opening theta (rad), Eq. 12.

    .. math:: F(\theta) = \sum_{i=1}^{3} a_i \sin(b_i\,\theta_{deg} + c_i)

    scaled by ``p.load_scale``. F(80 deg) = 35.2 N with the paper's coefficients.
    """
    td = np.asarray(theta, dtype=float) * RAD2DEG
    f = p.a1 * np.sin(p.b1 * td + p.c1) + p.a2 * np.sin(p.b2 * td + p.c2) + p.a3 * np.sin(p.b3 * td + p.c3)
    return p.load_scale * f


def load_torque(theta: Real, p: ServoParams) -> Real:
    r"""Aerodynamic torque M (N m) on the plate shaft, Eq. 11 by virtual work.

    .. math:: M = F \, \frac{dy}{d\theta}

    (equivalently ``M = P l_2 \cos(ABD)`` with the rod force ``P = F / \cos(ABC)``).
    """
    return load_force(theta, p) * dy_dtheta(theta, p)
