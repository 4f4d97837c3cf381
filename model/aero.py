"""Aerodynamic load on the butterfly plate, Eqs. 11-12.

The paper measured the torque M on the plate shaft, carried it to the piston through the linkage
(virtual work: ``F dy = M dtheta``) and fitted the piston force as a sum of three sines of the
opening in degrees. The fit is meaningful over the measured range only: F(0) = -8.0 N is an
extrapolation.

In the dynamics the load is :func:`piston_load`: F(theta) at every instant (``load_model =
"angle_dependent"``), or F(theta_target) held through the run (``"held_at_target"``, the paper's
"compensated in advance" reading of its dynamic study). Static curves always use F(theta).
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


def piston_load(theta: Real, p: ServoParams, target: float | None = None) -> Real:
    """The load force (N) the piston feels in the dynamics, by ``p.load_model``.

    ``angle_dependent``: :func:`load_force` of the present opening theta. ``held_at_target``:
    ``load_force(target)`` whatever theta, the load "compensated in advance" at the target's value
    (``target`` is the scenario's target field, rad; every scenario has one, also the kinds that
    do not steer to it). Without a target it falls back to F(theta).
    """
    if p.load_model == "held_at_target" and target is not None:
        return np.asarray(load_force(target, p)) + np.zeros_like(np.asarray(theta, dtype=float))
    return load_force(theta, p)


def load_torque(theta: Real, p: ServoParams) -> Real:
    r"""Aerodynamic torque M (N m) on the plate shaft, Eq. 11 by virtual work.

    .. math:: M = F \, \frac{dy}{d\theta}

    (equivalently ``M = P l_2 \cos(ABD)`` with the rod force ``P = F / \cos(ABC)``).
    """
    return load_force(theta, p) * dy_dtheta(theta, p)
