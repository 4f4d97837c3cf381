"""Mass flow through the fixed orifice and the nozzle-baffle curtain (Eqs. 2-3), and the static
flapper valve (Eqs. 4, 8, 13).

The paper writes the subsonic form only. Here the flow function is evaluated at
``max(p_down/p_up, critical ratio)``, which *is* the choked formula below the critical ratio, so the
two regimes join continuously by construction; the flow runs from the higher to the lower
pressure, either way. Within 0.1 % of equal pressures the flow function is continued linearly to
zero (a laminar end), so that dQ/dp stays finite at p2 = p0, as a stiff solver needs.

The nozzle's vent (``ServoParams.nozzle_area``): ``curtain`` is Eq. 3 as printed, the curtain area
``pi d2 x1`` uncapped (the ``paper`` preset); ``bore_limited`` (the ``physical`` preset) puts the
curtain and the nozzle's bore ``pi d2^2 / 4`` in series, ``1/A^2 = 1/Ac^2 + 1/Ab^2``
(:func:`area_curtain`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .types import Real

if TYPE_CHECKING:
    from .params import ServoParams

PR_LAMINAR = 0.999  # pressure ratio above which the flow function is continued linearly
P_FLOOR = 1e-12  # Pa, the smallest upstream pressure a ratio is taken of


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
    r = pd / np.maximum(pu, P_FLOOR)
    q = cd * area * pu / np.sqrt(R * tu) * flow_function(r, k)
    return np.where(forward, q, -q)


def area_orifice(p: ServoParams) -> float:
    """Fixed orifice area ``pi d1^2/4`` (m^2)."""
    return float(np.pi * p.d1**2 / 4.0)


def area_bore(p: ServoParams) -> float:
    """The nozzle's bore ``pi d2^2/4`` (m^2), the largest vent of the ``bore_limited`` law."""
    return float(np.pi * p.d2**2 / 4.0)


def area_curtain(x1: Real, p: ServoParams) -> Real:
    r"""The nozzle's vent area (m^2) at gap x1, by ``p.nozzle_area``.

    ``curtain`` (Eq. 3 as printed, the paper preset): :math:`A = A_c = \pi d_2 x_1`, uncapped,
    so a gap above d2/4 describes a vent larger than the nozzle itself.

    ``bore_limited`` (extension, the physical preset): the curtain and the bore
    :math:`A_b = \pi d_2^2/4` as two restrictions in series,

    .. math:: \frac{1}{A^2} = \frac{1}{A_c^2} + \frac{1}{A_b^2},
        \qquad A = \frac{A_c A_b}{\sqrt{A_c^2 + A_b^2}}

    (two orifices in series with one flow coefficient, incompressibly: the pressure drops add,
    each ``~ Q^2/A^2``). It is smooth, and joins the curtain at small gaps
    (``A/Ac = 1 - (Ac/Ab)^2/2 + ...``: within 0.5 % for x1 < d2/40) and the bore at large
    ones (``A/Ab = 1 - (Ab/Ac)^2/2 + ...``: within 0.5 % for x1 > 2.5 d2). A hard ``min()`` has a
    kink at x1 = d2/4 (dQ2/dx1 jumps to zero), which a stiff solver's Newton iteration and the
    linearisation (Eq. 8's gain) both feel; the series law has none, and it is a physical
    reading (the flow meets the bore, then the curtain), not a fitted blend. It lies below the
    min() everywhere, most at x1 = d2/4 (by a factor 1/sqrt(2)).
    """
    ac = np.pi * p.d2 * np.maximum(np.asarray(x1, dtype=float), 0.0)
    if p.nozzle_area == "curtain":
        return ac
    ab = area_bore(p)
    return ac * ab / np.sqrt(ac * ac + ab * ab)


def gap_for_area(area: Real, p: ServoParams) -> Real:
    """The inverse of :func:`area_curtain`: the gap x1 (m) whose vent area is ``area``.

    ``curtain``: ``area / (pi d2)``. ``bore_limited``: ``Ac = A Ab / sqrt(Ab^2 - A^2)``, closed
    form; NaN where the area reaches the bore (no gap vents that much).
    """
    a = np.asarray(area, dtype=float)
    if p.nozzle_area == "curtain":
        return a / (np.pi * p.d2)
    ab = area_bore(p)
    with np.errstate(divide="ignore", invalid="ignore"):
        ac = np.where(a < ab, a * ab / np.sqrt(np.maximum(ab * ab - a * a, 0.0)), np.nan)
    return ac / (np.pi * p.d2)


def q_in(p2: Real, p: ServoParams) -> Real:
    """Q1 (kg/s): supply p1 through the fixed orifice into the chamber, Eq. 2."""
    return orifice_flow(area_orifice(p), p.C1, p.p1, p.T_supply, p2, p.T2, p.k, p.R)


def q_out(p2: Real, x1: Real, p: ServoParams) -> Real:
    """Q2 (kg/s): chamber through the nozzle-baffle curtain (gap x1) to ambient p0, Eq. 3."""
    return vent_flow(area_curtain(x1, p), p2, p)


def vent_flow(area: Real, p2: Real, p: ServoParams) -> Real:
    """Q2 (kg/s) through a vent of the given area from the chamber to ambient p0."""
    return orifice_flow(area, p.C1, p2, p.T2, p.p0, p.T2, p.k, p.R)


def q_leak(p2: Real, d_leak: float, p: ServoParams) -> Real:
    """The ``chamber_leak`` fault's flow (kg/s): an orifice of diameter ``d_leak`` from the
    chamber to ambient p0, Eq. 2's law with C1 (:func:`vent_flow` of ``pi d_leak^2 / 4``)."""
    return vent_flow(np.pi * d_leak**2 / 4.0, p2, p)


def static_pressure(x1: Real, p: ServoParams, *, iterations: int = 80, d_leak: float = 0.0) -> Real:
    """Static chamber pressure p2 (Pa abs) at gap x1, the root of Q1(p2) = Q2(p2, x1).

    Q1 falls and Q2 rises with p2, so the root in [p0, p1] is unique; vectorised bisection finds
    it to machine precision (the paper used Newton-Raphson; bisection cannot diverge). With a
    ``chamber_leak`` of diameter ``d_leak`` the balance is Q1 = Q2 + Q_leak (:func:`q_leak`).
    """
    x1 = np.asarray(x1, dtype=float)
    lo = np.full(x1.shape, float(p.p0))
    hi = np.full(x1.shape, float(p.p1))
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        excess = q_in(mid, p) - q_out(mid, x1, p)
        if d_leak > 0.0:
            excess = excess - q_leak(mid, d_leak, p)
        lo = np.where(excess > 0, mid, lo)
        hi = np.where(excess > 0, hi, mid)
    out = 0.5 * (lo + hi)
    return out if out.ndim else float(out)


def gap_for_pressure(p2: Real, p: ServoParams) -> Real:
    """Inverse of :func:`static_pressure`: the gap x1 (m) whose static pressure is p2.

    Q2 is proportional to the vent area, so the area needed is ``Q1(p2)`` over Q2 per unit area,
    and the gap follows from :func:`gap_for_area` (closed form under either nozzle law). NaN
    where p2 lies outside the valve's range (at or below p0, at or above p1, or, bore-limited,
    below the pressure of the fully open bore).
    """
    p2 = np.asarray(p2, dtype=float)
    unit = vent_flow(np.pi * p.d2 * 1e-6, p2, p) / 1e-6  # Q2 per metre of the uncapped curtain
    with np.errstate(divide="ignore", invalid="ignore"):
        x1 = q_in(p2, p) / unit  # the gap of the curtain law
        if p.nozzle_area != "curtain":
            x1 = gap_for_area(np.pi * p.d2 * x1, p)
    ok = (p2 > p.p0) & (p2 < p.p1) & np.isfinite(x1)
    x1 = np.where(ok, x1, np.nan)
    return x1 if x1.ndim else float(x1)


def chamber_capacity(p: ServoParams, y: float = 0.0) -> tuple[float, float]:
    """The chamber's volume (m^3) and exponent in force at stroke y: ``dp2/dt = n R T2 / V (Q1 - Q2)``
    with the piston held.

    ``isothermal`` (Eq. 6): (V, 1). ``adiabatic``: (V, k). ``polytropic`` (growing volume): the
    grown volume ``V + A1 y`` and ``n_poly``.
    """
    if p.chamber == "isothermal":
        return p.V, 1.0
    if p.chamber == "adiabatic":
        return p.V, p.k
    return p.V + p.A1 * y, p.n_poly


def valve_linearisation(x1: float, p: ServoParams, y: float | None = None) -> dict[str, float]:
    r"""The flapper valve linearised about its static point at gap x1, Eqs. 4 and 8.

    .. math::
        \frac{V}{n R T_2}\dot{\delta p_2} + \left(\frac{\partial Q_2}{\partial p_2}
        - \frac{\partial Q_1}{\partial p_2}\right)\delta p_2 = -\frac{\partial Q_2}{\partial x_1}\delta x_1

    a first-order lag with ``tau = V / (n R T2 (dQ2/dp2 - dQ1/dp2))`` and static gain
    ``K = -(dQ2/dx1) / (dQ2/dp2 - dQ1/dp2)`` (Pa/m). The partial derivatives are central
    differences of Eqs. 2-3 (under the nozzle law in force). V and n are the chamber's in force
    (:func:`chamber_capacity`): the paper's Eq. 8 (isothermal) has n = 1 and the fixed V; the
    adiabatic fixed volume n = k; the growing (polytropic) chamber n_poly and the grown volume
    ``V + A1 y`` at the operating point, y the stroke there (default: the static opening at the
    point's pressure, from the closed stop; :func:`model.linearize.linearize` passes its own).
    Eq. 8 holds the piston still (dy/dt = 0): the growing chamber's ``p2 A1 dy/dt`` term and the
    load are the whole-system linearisation's business, not this one's.
    """
    p02 = float(static_pressure(x1, p))
    hp = 1e-4 * p02
    hx = 1e-6 * max(x1, 1e-6)
    dq1 = float(q_in(p02 + hp, p) - q_in(p02 - hp, p)) / (2 * hp)
    dq2p = float(q_out(p02 + hp, x1, p) - q_out(p02 - hp, x1, p)) / (2 * hp)
    dq2x = float(q_out(p02, x1 + hx, p) - q_out(p02, max(x1 - hx, 0.0), p)) / (x1 + hx - max(x1 - hx, 0.0))
    s = dq2p - dq1
    if y is None and p.chamber == "polytropic":
        from .actuator import static_opening
        from .linkage import y_of_theta

        y = float(y_of_theta(static_opening(p02, p), p))
    volume, exponent = chamber_capacity(p, 0.0 if y is None else y)
    return {
        "p2": p02,
        "gap": float(x1),
        "dQ1_dp2": dq1,
        "dQ2_dp2": dq2p,
        "dQ2_dx1": dq2x,
        "volume": volume,
        "exponent": exponent,
        "tau": volume / (exponent * p.R * p.T2 * s),
        "gain": -dq2x / s,
    }
