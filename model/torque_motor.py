"""Torque motor, Eq. 1: a static quadratic fit of the baffle displacement against current."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .types import Real

if TYPE_CHECKING:
    from .params import ServoParams


def baffle_displacement(i: Real, p: ServoParams) -> Real:
    r"""Baffle displacement xc (m) at coil current i (A), Eq. 1.

    .. math:: x_c = a_0 i^2 + b_0 i + c_0

    (the paper's fit in mm and mA, written in SI: a0 = -2.424e-3 m/A^2, b0 = 1.166e-3 m/A,
    c0 = 1.818e-6 m).
    """
    i = np.asarray(i, dtype=float)
    return p.tm_a0 * i**2 + p.tm_b0 * i + p.tm_c0


def gap(i: Real, p: ServoParams) -> Real:
    """Nozzle-baffle gap x1 = lc0 - xc (m), never negative (the baffle seats on the nozzle)."""
    return np.maximum(p.lc0 - baffle_displacement(i, p), 0.0)


def current_for_gap(x1: Real, p: ServoParams) -> Real:
    """Inverse of :func:`gap`: the current (A) on the rising branch of Eq. 1 giving gap x1.

    NaN where no current in 0..i_max gives that gap.
    """
    xc = p.lc0 - np.asarray(x1, dtype=float)
    a, b, c = p.tm_a0, p.tm_b0, p.tm_c0 - xc
    if abs(a) < 1e-300:
        i = -c / b
    else:
        disc = b * b - 4 * a * c
        with np.errstate(invalid="ignore"):
            # the root on the branch from 0 mA up to the fit's vertex (a < 0 in the paper's fit)
            i = (-b + np.sqrt(disc)) / (2 * a)
            i = np.where(disc >= 0, i, np.nan)
    i = np.where((i >= -1e-12) & (i <= p.i_max + 1e-12), np.clip(i, 0.0, p.i_max), np.nan)
    return i if np.ndim(i) else float(i)


def armature_rate(i_arm: Real, i_cmd: Real, p: ServoParams) -> Real:
    """Extension: first-order lag of the armature, ``di/dt = (i_cmd - i)/tau_tm``."""
    return (i_cmd - i_arm) / p.tau_tm if p.tau_tm > 0 else np.zeros_like(np.asarray(i_arm))
