"""Mass flow through the fixed orifice and the nozzle-baffle curtain (Eqs. 2-3), and the static
flapper valve (Eqs. 4, 8, 13).

The paper writes the subsonic form only. Here the flow function is evaluated at
``max(p_down/p_up, critical ratio)``, which *is* the choked formula below the critical ratio, so the
two regimes join continuously by construction; the flow runs from the higher to the lower
pressure, either way. Within 0.1 % of equal pressures the flow function is continued linearly to
zero (a laminar end), so that dQ/dp stays finite at p2 = p0, as a stiff solver needs. The curtain
area ``pi d2 x1`` is capped at the nozzle bore ``pi d2^2 / 4``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .types import Real

if TYPE_CHECKING:
    from .params import ServoParams

PR_LAMINAR = 0.999  # pressure ratio above which the flow function is continued linearly


def critical_ratio(k: float) -> float:
    """Critical pressure ratio ``(2/(k+1))^(k/(k-1))``: 0.528 for air."""
    return (2.0 / (k + 1.0)) ** (k / (k - 1.0))


def _psi_raw(r: Real, k: float) -> Real:
    return np.sqrt(np.maximum(2.0 * k / (k - 1.0) * (r ** (2.0 / k) - r ** ((k + 1.0) / k)), 0.0))


def flow_function(r: Real, k: float) -> Real:
    r"""Dimensionless flow function of a pressure ratio ``r = p_down/p_up`` in [0, 1].

    .. math::
        \psi(r) = \sqrt{\tfrac{2k}{k-1}\left(r^{2/k} - r^{(k+1)/k}\right)},
        \quad r \ge r_{cr};\qquad \psi(r) = \psi(r_{cr}),\ r < r_{cr}

    and ``psi(r) = psi(0.999) (1 - r)/0.001`` for r > 0.999.
    """
    r = np.clip(np.asarray(r, dtype=float), 0.0, 1.0)
    rc = critical_ratio(k)
    turb = _psi_raw(np.clip(r, rc, PR_LAMINAR), k)
    lam = _psi_raw(PR_LAMINAR, k) * (1.0 - r) / (1.0 - PR_LAMINAR)
    return np.where(r > PR_LAMINAR, lam, turb)


def orifice_flow(area: Real, cd: float, pa: Real, ta: Real, pb: Real, tb: Real, k: float, R: float) -> Real:
    r"""Mass flow (kg/s) from side a to side b through a restriction, Eqs. 2-3.

    .. math:: Q = C\,A\,\frac{p_u}{\sqrt{R T_u}}\,\psi(p_d/p_u)\,\mathrm{sign}(p_a - p_b)

    Positive from a to b; the upstream side sets p_u and T_u. Zero (not NaN) at pa = pb and for a
    zero area.
    """
    pa = np.asarray(pa, dtype=float)
    pb = np.asarray(pb, dtype=float)
    forward = pa >= pb
    pu = np.where(forward, pa, pb)
    pd = np.where(forward, pb, pa)
    tu = np.where(forward, ta, tb)
    r = pd / np.maximum(pu, 1e-12)
    q = cd * area * pu / np.sqrt(R * tu) * flow_function(r, k)
    return np.where(forward, q, -q)


def area_orifice(p: ServoParams) -> float:
    """Fixed orifice area ``pi d1^2/4`` (m^2)."""
    return float(np.pi * p.d1**2 / 4.0)


def area_curtain(x1: Real, p: ServoParams) -> Real:
    """Nozzle-baffle curtain area ``pi d2 x1``, capped at the bore ``pi d2^2/4`` (m^2)."""
    return np.pi * p.d2 * np.clip(np.asarray(x1, dtype=float), 0.0, p.d2 / 4.0)


def q_in(p2: Real, p: ServoParams) -> Real:
    """Q1 (kg/s): supply p1 through the fixed orifice into the chamber, Eq. 2."""
    return orifice_flow(area_orifice(p), p.C1, p.p1, p.T_supply, p2, p.T2, p.k, p.R)


def q_out(p2: Real, x1: Real, p: ServoParams) -> Real:
    """Q2 (kg/s): chamber through the nozzle-baffle curtain (gap x1) to ambient p0, Eq. 3."""
    return orifice_flow(area_curtain(x1, p), p.C1, p2, p.T2, p.p0, p.T2, p.k, p.R)


def static_pressure(x1: Real, p: ServoParams, *, iterations: int = 80) -> Real:
    """Static chamber pressure p2 (Pa abs) at gap x1, the root of Q1(p2) = Q2(p2, x1).

    Q1 falls and Q2 rises with p2, so the root in [p0, p1] is unique; vectorised bisection finds
    it to machine precision (the paper used Newton-Raphson; bisection cannot diverge).
    """
    x1 = np.asarray(x1, dtype=float)
    lo = np.full(x1.shape, float(p.p0))
    hi = np.full(x1.shape, float(p.p1))
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        excess = q_in(mid, p) - q_out(mid, x1, p)
        lo = np.where(excess > 0, mid, lo)
        hi = np.where(excess > 0, hi, mid)
    out = 0.5 * (lo + hi)
    return out if out.ndim else float(out)


def gap_for_pressure(p2: Real, p: ServoParams) -> Real:
    """Inverse of :func:`static_pressure`: the gap x1 (m) whose static pressure is p2.

    Q2 is proportional to the capped curtain area, so ``x1 = Q1(p2) / (dQ2/dx1)``. NaN where p2
    lies outside the valve's range (below the fully open nozzle's pressure, or above p1).
    """
    p2 = np.asarray(p2, dtype=float)
    unit = q_out(p2, 1e-6, p) / 1e-6  # Q2 per metre of gap, below the cap
    with np.errstate(divide="ignore", invalid="ignore"):
        x1 = q_in(p2, p) / unit
    ok = (p2 > p.p0) & (p2 < p.p1) & (x1 <= p.d2 / 4.0)
    x1 = np.where(ok, x1, np.nan)
    return x1 if x1.ndim else float(x1)


def valve_linearisation(x1: float, p: ServoParams) -> dict[str, float]:
    r"""The flapper valve linearised about its static point at gap x1, Eqs. 4 and 8.

    .. math::
        \frac{V}{R T_2}\dot{\delta p_2} + \left(\frac{\partial Q_2}{\partial p_2}
        - \frac{\partial Q_1}{\partial p_2}\right)\delta p_2 = -\frac{\partial Q_2}{\partial x_1}\delta x_1

    a first-order lag with ``tau = V / (R T2 (dQ2/dp2 - dQ1/dp2))`` and static gain
    ``K = -(dQ2/dx1) / (dQ2/dp2 - dQ1/dp2)`` (Pa/m). The partial derivatives are central
    differences of Eqs. 2-3.
    """
    p02 = float(static_pressure(x1, p))
    hp = 1e-4 * p02
    hx = 1e-6 * max(x1, 1e-6)
    dq1 = float(q_in(p02 + hp, p) - q_in(p02 - hp, p)) / (2 * hp)
    dq2p = float(q_out(p02 + hp, x1, p) - q_out(p02 - hp, x1, p)) / (2 * hp)
    dq2x = float(q_out(p02, x1 + hx, p) - q_out(p02, max(x1 - hx, 0.0), p)) / (x1 + hx - max(x1 - hx, 0.0))
    s = dq2p - dq1
    return {
        "p2": p02,
        "gap": float(x1),
        "dQ1_dp2": dq1,
        "dQ2_dp2": dq2p,
        "dQ2_dx1": dq2x,
        "tau": p.V / (p.R * p.T2 * s),
        "gain": -dq2x / s,
    }
