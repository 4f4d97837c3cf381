"""Four-bar (slider-crank) linkage between the piston and the plate shaft, Eq. 10.

Geometry (the plane of the mechanism; x along the stroke axis, origin at the plate shaft O):

* crank O-B, length l2, at angle ``beta + b0`` to the duct axis (beta = plate opening theta);
* connecting rod B-C, length l1, at angle g0 to the stroke axis with the valve closed;
* piston pin C on the stroke axis, lateral offset ``e = l2 sin b0 - l1 sin g0``; the piston moves
  towards the shaft as the stroke y grows.

All functions are pure and take numpy arrays as well as floats.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .types import FloatArray, Real

if TYPE_CHECKING:
    from .params import ServoParams


def _pin_x(theta: Real, l1: float, l2: float, b0: float, g0: float) -> Real:
    """x of the piston pin C for opening theta (the second half of Eq. 10)."""
    e = l2 * np.sin(b0) - l1 * np.sin(g0)
    h = e - l2 * np.sin(theta + b0)
    return l2 * np.cos(theta + b0) + np.sqrt(np.maximum(l1**2 - h**2, 0.0))


def stroke_of(theta: Real, l1: float, l2: float, b0: float, g0: float) -> Real:
    r"""Piston stroke y from the plate opening theta, Eq. 10.

    .. math::
        y = l_2\cos b_0 + l_1\cos g_0 - l_2\cos(\beta + b_0)
            - \sqrt{l_1^2 - (l_2\sin b_0 - l_1\sin g_0 - l_2\sin(\beta + b_0))^2}

    with beta = theta. y(0) = 0.
    """
    return _pin_x(0.0, l1, l2, b0, g0) - _pin_x(theta, l1, l2, b0, g0)


def y_of_theta(theta: Real, p: ServoParams) -> Real:
    """Stroke y (m) at plate opening theta (rad), Eq. 10."""
    return stroke_of(theta, p.l1, p.l2, p.b0, p.g0)


def dy_dtheta(theta: Real, p: ServoParams) -> Real:
    r"""Transmission ratio dy/dtheta (m/rad), the derivative of Eq. 10.

    .. math::
        \frac{dy}{d\theta} = l_2\sin(\theta+b_0) - \frac{h\,l_2\cos(\theta+b_0)}{\sqrt{l_1^2-h^2}},
        \quad h = l_2\sin b_0 - l_1\sin g_0 - l_2\sin(\theta+b_0)
    """
    e = p.l2 * np.sin(p.b0) - p.l1 * np.sin(p.g0)
    h = e - p.l2 * np.sin(theta + p.b0)
    root = np.sqrt(np.maximum(p.l1**2 - h**2, 1e-30))
    return p.l2 * np.sin(theta + p.b0) - h * p.l2 * np.cos(theta + p.b0) / root


def rod_angle(theta: Real, p: ServoParams) -> Real:
    """Angle of the connecting rod to the stroke axis (rad); near 90 deg the linkage locks."""
    e = p.l2 * np.sin(p.b0) - p.l1 * np.sin(p.g0)
    h = e - p.l2 * np.sin(theta + p.b0)
    return np.arcsin(np.clip(np.abs(h) / p.l1, 0.0, 1.0))


def theta_of_y(y: Real, p: ServoParams, *, iterations: int = 60) -> Real:
    """Inverse of Eq. 10: plate opening theta (rad) for a stroke y (m), by vectorised bisection.

    y(theta) rises monotonically over 0..90 deg for an assembled, non-locking linkage (see
    :func:`check_assembly`); y outside 0..y(90 deg) is clipped to the ends.
    """
    y = np.asarray(y, dtype=float)
    lo = np.zeros_like(y)
    hi = np.full_like(y, np.pi / 2)
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        below = y_of_theta(mid, p) < y
        lo = np.where(below, mid, lo)
        hi = np.where(below, hi, mid)
    out = 0.5 * (lo + hi)
    return out if out.ndim else float(out)


def joints(theta: Real, p: ServoParams) -> dict[str, FloatArray]:
    """Positions (m) of every joint in the mechanism's plane, for the 3D scene.

    Returns a dict of ``(..., 2)`` arrays: ``shaft`` (O, the plate shaft), ``crank_pin`` (B),
    ``piston_pin`` (C, on the stroke axis) and ``piston_pin_closed`` (C at theta = 0). The stroke
    axis is x; the piston moves in -x as y grows.
    """
    theta = np.asarray(theta, dtype=float)
    e = p.l2 * np.sin(p.b0) - p.l1 * np.sin(p.g0)
    bx = p.l2 * np.cos(theta + p.b0)
    by = p.l2 * np.sin(theta + p.b0)
    cx = _pin_x(theta, p.l1, p.l2, p.b0, p.g0)
    zeros = np.zeros_like(theta)
    return {
        "shaft": np.stack([zeros, zeros], axis=-1),
        "crank_pin": np.stack([bx, by], axis=-1),
        "piston_pin": np.stack([cx, zeros + e], axis=-1),
        "piston_pin_closed": np.stack([zeros + _pin_x(0.0, p.l1, p.l2, p.b0, p.g0), zeros + e], axis=-1),
    }


def check_assembly(p: ServoParams, *, lock_angle: float = np.deg2rad(85.0)) -> None:
    """Raise :class:`ValueError` if the linkage cannot assemble or locks within 0..90 deg."""
    theta = np.linspace(0.0, np.pi / 2, 181)
    e = p.l2 * np.sin(p.b0) - p.l1 * np.sin(p.g0)
    h = e - p.l2 * np.sin(theta + p.b0)
    if np.any(np.abs(h) >= p.l1):
        raise ValueError(
            "the linkage cannot assemble over 0..90 deg: the rod l1 is too short for the crank l2 "
            "at these angles b0, g0"
        )
    if np.any(rod_angle(theta, p) > lock_angle) or np.any(dy_dtheta(theta, p) <= 0):
        raise ValueError(
            "the linkage locks (toggle) within 0..90 deg: the stroke stops rising with the opening; "
            "change b0, g0, l1 or l2"
        )
