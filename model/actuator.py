r"""Spring-return pneumatic actuator: force balance, friction and end stops, Eq. 9.

.. math:: p_2 A_1 - p_0 A_{01} = m_y \ddot y + B_y \dot y + k_y (y + y_0) + F + f

y is the stroke from the closed stop, F the aerodynamic load carried through the linkage
(:mod:`model.aero`), f the piston friction. The end stops at y = 0 and y = stroke hold the piston:
:mod:`model.system` switches the mechanical equations off while the piston rests on a stop and the
forces press it there, and on again when the net force exceeds the static friction.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .aero import load_force, piston_load
from .linkage import y_of_theta
from .types import Real

if TYPE_CHECKING:
    from .params import ServoParams


def drive_force(p2: Real, y: Real, theta: Real, p: ServoParams, target: float | None = None) -> Real:
    """Net force (N) on the piston without damping and friction: pressure - spring - load.

    The load is :func:`model.aero.piston_load`: F(theta), or F(target) held under
    ``load_model = "held_at_target"`` (``target`` the scenario's, rad).
    """
    return (p2 * p.A1 - p.p0 * p.A01) - spring_force(y, p) - piston_load(theta, p, target)


def spring_force(y: Real, p: ServoParams) -> Real:
    """Return-spring force ``ky (y + y0) = ky y + preload`` (N); also right for ky = 0."""
    return p.ky * np.asarray(y, dtype=float) + p.preload


def friction_force(v: Real, p: ServoParams) -> Real:
    r"""Piston friction f (N) opposing the velocity v.

    ``smooth`` (the paper preset): :math:`f = F_c \tanh(v / v_s)`.
    ``stribeck`` (extension): :math:`f = [F_c + (F_s - F_c) e^{-(v/v_{st})^2}] \tanh(v/v_s)`.
    ``stick_slip`` (the physical preset): the same sliding law, and a piston that sticks: the
    hybrid ``stuck`` mode (:mod:`model.hybrid`) holds it at rest while ``|F_net| <= F_s``, so the
    smoothed sign acts only while sliding, outside the stick band ``|v| < 3 v_s``.
    The viscous part is By*v, kept separately as in Eq. 9.
    """
    v = np.asarray(v, dtype=float)
    sgn = np.tanh(v / p.v_smooth)
    if p.friction != "smooth":
        return (p.Fc + (p.Fs - p.Fc) * np.exp(-((v / p.v_stribeck) ** 2))) * sgn
    return p.Fc * sgn


def static_friction(p: ServoParams) -> float:
    """The force (N) needed to start the piston from rest."""
    return float(p.Fc if p.friction == "smooth" else p.Fs)


def acceleration(
    p2: Real, y: Real, v: Real, theta: Real, p: ServoParams, target: float | None = None
) -> Real:
    """Piston acceleration (m/s^2) off the stops, Eq. 9 solved for y'' (load as in :func:`drive_force`)."""
    return (drive_force(p2, y, theta, p, target) - p.By * v - friction_force(v, p)) / p.my


def holding_pressure(theta: Real, p: ServoParams) -> Real:
    """Chamber pressure p2 (Pa abs) that statically holds opening theta, no friction (Eq. 9 at rest).

    Always with F(theta) (a static curve), whatever ``load_model``: at the target the held load
    equals it, so the feed-forward current of the target is the same under both.

    ``p2 = (p0 A01 + ky (y + y0) + F(theta)) / A1``. It peaks (about 64 kPa gauge near 67 deg
    with the paper preset) and falls beyond: past the peak the plate is statically unstable at
    constant pressure.
    """
    theta = np.asarray(theta, dtype=float)
    return (p.p0 * p.A01 + spring_force(y_of_theta(theta, p), p) + load_force(theta, p)) / p.A1


def static_opening(p2: Real, p: ServoParams, *, n_grid: int = 1801) -> Real:
    """Static opening theta (rad) reached from the closed stop at chamber pressure p2.

    The plate opens until the holding pressure first equals p2 (the stable, rising branch); below
    the closed-stop holding pressure it stays at 0, above the peak it runs to the open stop.
    Friction is ignored (it adds a hysteresis band of ``+- Fc/A1``).
    """
    p2 = np.asarray(p2, dtype=float)
    grid = np.linspace(0.0, p.theta_max, n_grid)
    ph = np.asarray(holding_pressure(grid, p))
    # first index where the holding pressure exceeds p2 (the piston stops there)
    exceeds = ph[None, :] >= p2.reshape(-1, 1)
    first = np.where(exceeds.any(axis=1), exceeds.argmax(axis=1), n_grid - 1)
    j = np.clip(first, 1, n_grid - 1)
    # linear interpolation between grid points j-1 and j
    ph0, ph1 = ph[j - 1], ph[j]
    frac = np.clip((p2.ravel() - ph0) / np.where(ph1 != ph0, ph1 - ph0, 1.0), 0.0, 1.0)
    th = grid[j - 1] + frac * (grid[j] - grid[j - 1])
    th = np.where(first == 0, 0.0, th)
    th = np.where(~exceeds.any(axis=1), p.theta_max, th)
    th = th.reshape(p2.shape)
    return th if th.ndim else float(th)
