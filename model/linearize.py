"""Linearisation: the paper's Eq. 8 for the flapper valve, and the whole system numerically.

The whole-system linearisation perturbs the right-hand side of :mod:`model.system` about a static
equilibrium at opening ``theta`` (off the stops, so the mechanics are free), with the coil current
as the input. States [p2, y, v] (plus the armature current with the lag on); outputs theta and p2.
The smooth friction linearises to a viscous term ``Fc / v_smooth`` (1650 N s/m at the defaults),
the source of the fast pole near -5e3 1/s. The friction that sticks (``stick_slip``, the physical
preset's) is linearised on its sliding branch: the free mode's right-hand side, the smoothed
Coulomb-Stribeck law, whose slope at rest is ``Fs / v_smooth`` (24000 N s/m in the physical
preset). The stuck mode has no small-signal response (the plate does not move until the net force
passes Fs), so the linear model describes a piston that slides, a small-signal response about a
free equilibrium; it does not describe the dead band of +-Fs that a stuck plate shows.

Under the options in force: the chamber (isothermal, adiabatic, polytropic with the volume grown
to ``V + A1 y``) and the nozzle law enter through :func:`model.system.rhs`; the load model too, the
operating point being the target (``held_at_target`` holds the load at F(theta) of the operating
point, so the load's slope dF/dtheta drops out of the stiffness). Eq. 8 (:attr:`Linearisation.eq8`)
uses the chamber in force with the stroke of the operating point
(:func:`model.flow.valve_linearisation`); it holds the piston still, so the load model does not
enter it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy import signal

from .actuator import holding_pressure
from .flow import gap_for_pressure, valve_linearisation
from .linkage import dy_dtheta, y_of_theta
from .params import ServoParams
from .scenario import Controller, Scenario
from .system import FREE, ModelError, make_context, rhs
from .torque_motor import current_for_gap


@dataclass(frozen=True)
class Linearisation:
    """A linear model about an operating point (SI)."""

    theta: float
    current: float
    p2: float
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: tuple[str, ...]
    outputs: tuple[str, ...]
    eq8: dict[str, float]

    def poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.A)

    def transfer_function(self, output: str = "theta") -> tuple[np.ndarray, np.ndarray]:
        """Numerator and denominator (descending powers of s) from current to ``output``."""
        k = self.outputs.index(output)
        num, den = signal.ss2tf(self.A, self.B, self.C[k : k + 1], self.D[k : k + 1])
        return num[0], den

    def bode(self, output: str = "theta", w: Any = None) -> dict[str, np.ndarray]:
        """Magnitude (dB) and phase (deg) from current to ``output`` at angular frequencies w."""
        w = np.logspace(-1, 4, 200) if w is None else np.asarray(w, dtype=float)
        h = self.freqresp(output, w)
        return {"w": w, "mag_db": 20 * np.log10(np.abs(h)), "phase_deg": np.unwrap(np.angle(h)) * 180 / np.pi}

    def freqresp(self, output: str, w: np.ndarray) -> np.ndarray:
        k = self.outputs.index(output)
        s = 1j * w
        n = self.A.shape[0]
        out = np.empty(w.shape, dtype=complex)
        for j, sj in enumerate(s):
            out[j] = (self.C[k] @ np.linalg.solve(sj * np.eye(n) - self.A, self.B[:, 0])) + self.D[k, 0]
        return out

    def margins(self, controller: Controller | None = None, w: Any = None) -> dict[str, Any]:
        """Margins of the angle loop ``L = C(s) G(s)`` with the PID C (derivative on the measured
        angle, which gives the same loop gain), from python-control, and the Nyquist check of the
        closed loop around the plant's unstable pole: :func:`model.stability.loop_margins`."""
        from .stability import loop_margins

        c = Controller() if controller is None else controller.at(self.theta)  # a schedule's gains here
        return loop_margins(self.A, self.B, self.C[self.outputs.index("theta")], c, w)

    def to_dict(self) -> dict[str, Any]:
        num, den = self.transfer_function("theta")
        poles = self.poles()
        return {
            "theta": self.theta,
            "current": self.current,
            "p2": self.p2,
            "states": list(self.states),
            "outputs": list(self.outputs),
            "A": self.A.tolist(),
            "B": self.B.tolist(),
            "C": self.C.tolist(),
            "D": self.D.tolist(),
            "poles": {"re": poles.real.tolist(), "im": poles.imag.tolist()},
            "transfer_function_theta": {"num": num.tolist(), "den": den.tolist()},
            "eq8": self.eq8,
        }


def linearize(p: ServoParams, theta: float) -> Linearisation:
    """Linearise the whole system about the static equilibrium at opening ``theta`` (rad)."""
    if not 0.0 < theta < p.theta_max:
        raise ModelError("theta must lie strictly between the stops to linearise the free piston")
    p2 = float(holding_pressure(theta, p))
    x1 = float(gap_for_pressure(p2, p))
    i0 = float(current_for_gap(x1, p)) if np.isfinite(x1) else float("nan")
    if not np.isfinite(i0):
        raise ModelError(f"theta = {np.rad2deg(theta):g} deg cannot be held within 0 .. {p.i_max * 1e3:g} mA")
    sc = Scenario(kind="current_step", current=i0, target=theta)  # the target: a held load's
    ctx = make_context(p, sc)
    lag = p.tau_tm > 0
    idx = [0, 1, 2] + ([4] if lag else [])
    y0 = float(y_of_theta(theta, p))
    x0 = np.array([p2, y0, 0.0, 0.0, i0])

    def f(x: np.ndarray, u: float) -> np.ndarray:
        sc_u = sc.model_copy(update={"current": min(max(u, 0.0), p.i_max)})
        c = replace(ctx, sc=sc_u)  # the same tables and target, another input current
        return rhs(0.0, x, c, FREE)[idx]

    n = len(idx)
    A = np.zeros((n, n))
    scale = np.array([1.0, 1e-5, 1e-4, 1.0, 1e-5])
    for j, sj in enumerate(idx):
        h = scale[sj]
        xp, xm = x0.copy(), x0.copy()
        xp[sj] += h
        xm[sj] -= h
        A[:, j] = (f(xp, i0) - f(xm, i0)) / (2 * h)
    hu = 1e-6
    B = ((f(x0, i0 + hu) - f(x0, i0 - hu)) / (2 * hu)).reshape(n, 1)
    C = np.zeros((2, n))
    C[0, 1] = 1.0 / float(dy_dtheta(theta, p))  # theta = y / (dy/dtheta) to first order
    C[1, 0] = 1.0
    D = np.zeros((2, 1))
    names = ("p2", "y", "v") + (("i",) if lag else ())
    return Linearisation(theta, i0, p2, A, B, C, D, names, ("theta", "p2"), valve_linearisation(x1, p, y0))
