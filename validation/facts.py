"""The model's numbers the report quotes: static facts of the linkage and the n-family, and small
measures over a study's results. No plotting and no text here."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from model import ServoParams, SimResult
from model.actuator import holding_pressure, static_opening
from model.aero import load_force, load_torque
from model.flow import static_pressure
from model.linkage import rod_angle, y_of_theta
from model.static import N_FAMILY
from model.torque_motor import gap

from .paper import DEG


def kpa_g(p2: Any, p: ServoParams) -> npt.NDArray[np.float64]:
    """Pa absolute -> kPa gauge (a 0-d array for a scalar)."""
    return (np.asarray(p2, dtype=float) - p.p0) / 1e3


def ts(r: SimResult | None) -> float | None:
    """The 2 % settling time of p2 (None: no run, or not settled)."""
    return None if r is None else r.metrics["p2"].settling_time_2pct


def ratio(a: float | None, b: float | None) -> str:
    """``a / b`` to one decimal, 'n/a' when either is undefined.

    >>> ratio(3.0, 2.0), ratio(None, 1.0)
    ('1.5', 'n/a')
    """
    return "n/a" if a is None or b is None or b == 0 else f"{a / b:.1f}"


def monotone(xs: Sequence[float | None], decreasing: bool) -> bool | None:
    """Whether the defined values of ``xs`` strictly rise (or fall); None with fewer than two.

    >>> monotone([1.0, None, 2.0], decreasing=False), monotone([1.0], decreasing=True)
    (True, None)
    """
    v = [x for x in xs if x is not None]
    if len(v) < 2:
        return None
    d = np.diff(v)
    return bool(np.all(d < 0) if decreasing else np.all(d > 0))


def theta_span(p: ServoParams, lo_kpa: float, hi_kpa: float) -> tuple[float, float, float]:
    """The openings (deg) whose holding pressure lies within lo..hi kPa gauge or above lo
    (the band the hot test crossed): first entry on the rising branch, and the end of travel."""
    th = np.linspace(0.0, p.theta_max, 9001)
    ph = kpa_g(holding_pressure(th, p), p)
    inside = ph >= lo_kpa
    if not inside.any():
        return math.nan, math.nan, 0.0
    a = float(th[np.argmax(inside)]) / DEG
    b = float(th[-1]) / DEG
    return a, b, b - a


def linkage_facts(p: ServoParams) -> dict[str, float]:
    """The linkage's angles, the peaks of F and M, the holding pressure at 80 deg and its peak."""
    th = np.linspace(0.0, p.theta_max, 9001)
    ph = kpa_g(holding_pressure(th, p), p)
    k = int(np.argmax(ph))
    M = load_torque(th, p)
    F = load_force(th, p)
    return {
        "b0": p.b0 / DEG,
        "g0": p.g0 / DEG,
        "stroke_mm": p.stroke_eff * 1e3,
        "M_peak_deg": float(th[int(np.argmax(M))]) / DEG,
        "M_peak": float(np.max(M)),
        "F_peak_deg": float(th[int(np.argmax(F))]) / DEG,
        "rod_max_deg": float(np.max(rod_angle(th, p))) / DEG,
        "ph80": float(kpa_g(holding_pressure(80 * DEG, p), p)),
        "ph_peak": float(ph[k]),
        "ph_peak_deg": float(th[k]) / DEG,
        "ph90": float(ph[-1]),
        "swept_mL_80": float(p.A1 * y_of_theta(80 * DEG, p)) * 1e6,
    }


def _n_facts(
    p: ServoParams, nn: float, th: npt.NDArray[np.float64], x: npt.NDArray[np.float64]
) -> dict[str, float]:
    q = p.with_n(nn)
    p2 = kpa_g(static_pressure(x, q), q)
    c = np.polyfit(x, p2, 1)
    rng = float(p2.max() - p2.min())
    nonlin = float(np.abs(p2 - np.polyval(c, x)).max()) / rng * 100.0
    ph = np.asarray(holding_pressure(th, q))
    k = int(np.argmax(ph))
    p_lo = float(static_pressure(gap(0.0, q), q))  # the least p2 the torque motor can give
    th_lo = float(static_opening(p_lo, q)) / DEG
    th_peak = float(th[k]) / DEG
    controllable = max(0.0, th_peak - th_lo) if p_lo < ph[k] else 0.0
    return {
        "n": nn,
        "d2_mm": q.d2 * 1e3,
        "p2_max": float(p2.max()),
        "p2_min": float(p2.min()),
        "range": rng,
        "nonlin_pct": nonlin,
        "p2_0mA": float(kpa_g(p_lo, q)),
        "theta_0mA": th_lo if p_lo < ph[k] else p.theta_max / DEG,
        "controllable_deg": controllable,
    }


def n_family_facts(p: ServoParams) -> list[dict[str, float]]:
    """For each n: the pressure limits over the gap 0..lc0, non-linearity, controllable openings."""
    th = np.linspace(0.0, p.theta_max, 4001)
    x = np.linspace(0.0, p.lc0, 401)
    return [_n_facts(p, nn, th, x) for nn in N_FAMILY]
