"""Static characteristics: torque motor, flapper valve, actuator, the whole chain, the n-family.

Each function returns a :class:`StaticCurve`: named columns (SI) with units, so the CLI, the API
and the report print and plot them the same way.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .actuator import holding_pressure, static_opening
from .aero import load_force, load_torque
from .flow import static_pressure
from .linkage import dy_dtheta, y_of_theta
from .params import ServoParams
from .torque_motor import baffle_displacement, gap
from .types import FloatArray, Real

N_FAMILY = (1.28, 0.94, 0.64, 0.48, 0.32)
CURVES = ("torque_motor", "flapper", "actuator", "chain", "n_family")


@dataclass(frozen=True)
class StaticCurve:
    """A static curve: ``columns`` of equal length, their SI ``units``, and notes."""

    name: str
    columns: dict[str, np.ndarray]
    units: dict[str, str]
    notes: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "units": self.units,
            "columns": {k: np.asarray(v).tolist() for k, v in self.columns.items()},
            "notes": self.notes,
        }


def _currents(p: ServoParams, n: int) -> np.ndarray:
    return np.linspace(0.0, p.i_max, n)


def _arrays(cols: dict[str, Real]) -> dict[str, FloatArray]:
    return {k: np.asarray(v, dtype=float) for k, v in cols.items()}


def torque_motor_curve(p: ServoParams, n: int = 101) -> StaticCurve:
    """Eq. 1: baffle displacement and gap against current."""
    i = _currents(p, n)
    return StaticCurve(
        "torque_motor",
        _arrays({"current": i, "xc": baffle_displacement(i, p), "gap": gap(i, p)}),
        {"current": "A", "xc": "m", "gap": "m"},
    )


def flapper_curve(p: ServoParams, n: int = 101) -> StaticCurve:
    """Static p2 against gap (0..lc0) and against current (0..i_max), from Q1 = Q2."""
    i = _currents(p, n)
    x1 = np.linspace(0.0, p.lc0, n)
    return StaticCurve(
        "flapper",
        _arrays(
            {
                "gap": x1,
                "p2_of_gap": static_pressure(x1, p),
                "current": i,
                "p2_of_current": static_pressure(gap(i, p), p),
            }
        ),
        {"gap": "m", "p2_of_gap": "Pa", "current": "A", "p2_of_current": "Pa"},
        {"n": p.n},
    )


def actuator_curve(p: ServoParams, n: int = 91) -> StaticCurve:
    """Holding pressure against opening (theta -> p2), with stroke, load and transmission.

    The curve is not monotonic: past its peak the plate is statically unstable at constant p2.
    """
    th = np.linspace(0.0, p.theta_max, n)
    ph = np.asarray(holding_pressure(th, p))
    k = int(np.argmax(ph))
    return StaticCurve(
        "actuator",
        _arrays(
            {
                "theta": th,
                "p2": ph,
                "y": y_of_theta(th, p),
                "F": load_force(th, p),
                "M": load_torque(th, p),
                "dy_dtheta": dy_dtheta(th, p),
            }
        ),
        {"theta": "rad", "p2": "Pa", "y": "m", "F": "N", "M": "N*m", "dy_dtheta": "m/rad"},
        {"peak_p2": float(ph[k]), "peak_theta": float(th[k]), "breakaway_p2": p.breakaway_pressure},
    )


def chain_curve(p: ServoParams, n: int = 101) -> StaticCurve:
    """The whole static chain: current -> gap -> p2 -> theta (from the closed stop, no friction)."""
    i = _currents(p, n)
    x1 = gap(i, p)
    p2 = static_pressure(x1, p)
    th = static_opening(p2, p)
    return StaticCurve(
        "chain",
        _arrays({"current": i, "gap": x1, "p2": p2, "theta": th}),
        {"current": "A", "gap": "m", "p2": "Pa", "theta": "rad"},
    )


def n_family(p: ServoParams, ns: tuple[float, ...] = N_FAMILY, n: int = 101) -> StaticCurve:
    """The paper's family of flapper curves for several n (d1 fixed, d2 scaled), p2 against gap."""
    x1 = np.linspace(0.0, p.lc0, n)
    cols: dict[str, np.ndarray] = {"gap": x1}
    units = {"gap": "m"}
    d2 = {}
    for nn in ns:
        q = p.with_n(nn)
        key = f"p2_n{nn:g}"
        cols[key] = np.asarray(static_pressure(x1, q))
        units[key] = "Pa"
        d2[key] = q.d2
    return StaticCurve("n_family", cols, units, {"n": list(ns), "d2": d2})


def static_curve(name: str, p: ServoParams, n: int | None = None) -> StaticCurve:
    """The static curve ``name`` (one of :data:`CURVES`)."""
    funcs = {
        "torque_motor": torque_motor_curve,
        "flapper": flapper_curve,
        "actuator": actuator_curve,
        "chain": chain_curve,
        "n_family": n_family,
    }
    if name not in funcs:
        raise ValueError(f"curve = {name!r} is not known; allowed: {', '.join(CURVES)}")
    f = funcs[name]
    return f(p) if n is None else f(p, n=n)  # type: ignore[operator]
