"""The baseline the speed figures are measured against: scipy's ``solve_ivp(method="LSODA")`` over
a plain-Python right-hand side of the same model (``math`` on floats, no numpy inside the rhs).

The hybrid logic (end-stop segments, terminal events, inelastic contact, release on static
friction) is that of :mod:`model.system`, with solve_ivp's own event location. Only the paper
preset's options are written here (isothermal chamber, smooth friction, static torque motor) and
the two benchmark scenarios (``feedforward_step``, ``angle_step``); :func:`check_against_model`
compares this rhs with the model's at a few states, so the baseline stays the same model.
"""

from __future__ import annotations

import bisect
import math
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from model.system import STATES, Context, initial_state, make_context, rhs, time_grid

FREE, LOW, HIGH = 0, 1, 2


def _interp(x: float, xp: list[float], fp: list[float]) -> float:
    if x <= xp[0]:
        return fp[0]
    if x >= xp[-1]:
        return fp[-1]
    j = bisect.bisect_right(xp, x)
    x0, x1 = xp[j - 1], xp[j]
    return fp[j - 1] + (fp[j] - fp[j - 1]) * (x - x0) / (x1 - x0)


def _psi(r: float, k: float) -> float:
    def raw(rr: float) -> float:
        return math.sqrt(max(2 * k / (k - 1) * (rr ** (2 / k) - rr ** ((k + 1) / k)), 0.0))

    r = min(max(r, 0.0), 1.0)
    if r > 0.999:
        return raw(0.999) * (1 - r) / 0.001
    rc = (2 / (k + 1)) ** (k / (k - 1))
    return raw(min(max(r, rc), 0.999))


def _flow(area: float, cd: float, pa: float, ta: float, pb: float, tb: float, k: float, R: float) -> float:
    if pa >= pb:
        return cd * area * pa / math.sqrt(R * ta) * _psi(pb / max(pa, 1e-12), k)
    return -cd * area * pb / math.sqrt(R * tb) * _psi(pa / max(pb, 1e-12), k)


class PlainModel:
    """The paper-preset servo valve as plain-Python floats."""

    def __init__(self, ctx: Context) -> None:
        p, sc = ctx.p, ctx.sc
        if p.chamber != "isothermal" or p.friction != "smooth" or p.tau_tm > 0:
            raise ValueError("the baseline covers the paper preset's options only")
        if sc.kind not in ("feedforward_step", "angle_step"):
            raise ValueError("the baseline covers feedforward_step and angle_step only")
        self.p, self.sc, self.ctx = p, sc, ctx
        self.yg = ctx.y_grid.tolist()
        self.thg = ctx.theta_grid.tolist()
        self.iffg = ctx.iff_grid.tolist()
        self.a_in = math.pi * p.d1**2 / 4

    def theta(self, y: float) -> float:
        return _interp(y, self.yg, self.thg)

    def load(self, th: float) -> float:
        p = self.p
        td = th * 180 / math.pi
        f = p.a1 * math.sin(p.b1 * td + p.c1) + p.a2 * math.sin(p.b2 * td + p.c2)
        return p.load_scale * (f + p.a3 * math.sin(p.b3 * td + p.c3))

    def drive(self, p2: float, y: float, th: float) -> float:
        p = self.p
        return (p2 * p.A1 - p.p0 * p.A01) - (p.ky * y + p.preload) - self.load(th)

    def current(self, t: float, y: float, v: float, th: float) -> float:
        p, sc = self.p, self.sc
        if t < sc.t_step:
            return sc.initial_current
        if sc.kind == "feedforward_step":
            return self.ctx.i_ff_target
        c = sc.controller
        e = sc.target - th
        ff = _interp(sc.target, self.thg, self.iffg) if c.feedforward else 0.0
        h = p.l2 * math.sin(p.b0) - p.l1 * math.sin(p.g0) - p.l2 * math.sin(th + p.b0)
        dydth = p.l2 * math.sin(th + p.b0) - h * p.l2 * math.cos(th + p.b0) / math.sqrt(
            max(p.l1**2 - h * h, 1e-30)
        )
        u = ff + c.kp * e - c.kd * v / dydth
        return min(max(u, 0.0), p.i_max)

    def rhs(self, t: float, x: Any, mode: int) -> list[float]:
        p = self.p
        p2, y, v = float(x[0]), float(x[1]), float(x[2])
        th = self.theta(y)
        i = self.current(t, y, v, th)
        x1 = max(p.lc0 - (p.tm_a0 * i * i + p.tm_b0 * i + p.tm_c0), 0.0)
        a_out = math.pi * p.d2 * min(max(x1, 0.0), p.d2 / 4)
        q1 = _flow(self.a_in, p.C1, p.p1, p.T_supply, p2, p.T2, p.k, p.R)
        q2 = _flow(a_out, p.C1, p2, p.T2, p.p0, p.T2, p.k, p.R)
        dp2 = p.R * p.T2 / p.V * (q1 - q2)
        if mode != FREE:
            return [dp2, 0.0, 0.0, 0.0, 0.0]
        f = self.drive(p2, y, th) - p.By * v - p.Fc * math.tanh(v / p.v_smooth)
        return [dp2, v, f / p.my, 0.0, 0.0]


def check_against_model(ctx: Context) -> float:
    """Largest relative difference between this rhs and :func:`model.system.rhs` at a few states."""
    m = PlainModel(ctx)
    worst = 0.0
    for x in ([1.2e5, 0.0, 0.0, 0, 0], [1.6e5, 0.02, 0.05, 0, 0], [1.63e5, 0.04, -0.01, 0, 0]):
        for mode in (FREE, LOW):
            a = np.array(m.rhs(0.5, x, mode))
            b = rhs(0.5, np.array(x, dtype=float), ctx, mode)
            worst = max(worst, float(np.max(np.abs(a - b) / (np.abs(b) + 1e-9))))
    return worst


class CompiledRhsModel(PlainModel):
    """The same, with the rhs of the compiled path (numba) called from Python: what a library
    integrator (scipy's LSODA) gives with a compiled right-hand side but Python between steps."""

    def __init__(self, ctx: Context) -> None:
        from model import compiled

        super().__init__(ctx)
        self._c = compiled
        self._P, self._tm, self._vl = compiled.pack(ctx)
        self._out = np.empty(5)

    def rhs(self, t: float, x: Any, mode: int) -> Any:
        c = self.ctx
        xx = np.asarray(x, dtype=float)
        self._c.rhs_into(
            t, xx, mode, self._P, c.theta_grid, c.y_grid, c.iff_grid, self._tm, self._vl, self._out
        )
        return self._out.copy()


def run_baseline(
    ctx: Context, t_eval: np.ndarray, model: type[PlainModel] = PlainModel
) -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """Integrate like :mod:`model.system`: LSODA in segments split by terminal end-stop events."""
    m = model(ctx)
    sv = ctx.sc.solver
    atol = [sv.atol[s] for s in STATES]
    x = initial_state(ctx)
    stroke, fs = ctx.stroke, ctx.f_static

    def mode_at_rest(xx: Any) -> int:
        d = m.drive(xx[0], xx[1], m.theta(xx[1]))
        if xx[1] <= 0 and d <= fs:
            return LOW
        if xx[1] >= stroke and -d <= fs:
            return HIGH
        return FREE

    mode = mode_at_rest(x)
    t0, t_end = 0.0, float(t_eval[-1])
    ts, xs, nfev = [], [], 0
    while t0 < t_end:
        if mode == FREE:

            def e_low(t: float, xx: Any) -> float:
                return xx[1]

            def e_high(t: float, xx: Any) -> float:
                return xx[1] - stroke

            e_low.terminal, e_low.direction = True, -1  # type: ignore[attr-defined]
            e_high.terminal, e_high.direction = True, 1  # type: ignore[attr-defined]
            evs = [e_low, e_high]
        else:
            sign = 1.0 if mode == LOW else -1.0

            def e_rel(t: float, xx: Any, _s: float = sign) -> float:
                return _s * m.drive(xx[0], xx[1], m.theta(xx[1])) - fs

            e_rel.terminal, e_rel.direction = True, 1  # type: ignore[attr-defined]
            evs = [e_rel]
        grid = t_eval[(t_eval >= t0) if not ts else (t_eval > t0)]

        def fun(t: float, xx: Any, _m: int = mode) -> list[float]:
            return m.rhs(t, xx, _m)

        sol = solve_ivp(
            fun, (t0, t_end), x, method="LSODA", t_eval=grid, events=evs,
            rtol=sv.rtol, atol=atol,
        )  # fmt: skip
        nfev += sol.nfev
        if sol.t.size:
            ts.append(sol.t)
            xs.append(sol.y)
        if sol.status != 1:
            break
        k = next(j for j, te in enumerate(sol.t_events) if te.size)
        te, xe = float(sol.t_events[k][0]), sol.y_events[k][0].copy()
        if mode == FREE:
            xe[1] = 0.0 if k == 0 else stroke
            xe[2] = 0.0
            mode = mode_at_rest(xe)
        else:
            mode = FREE
        t0, x = te, xe
    X = np.concatenate(xs, axis=1)
    X[1] = np.clip(X[1], 0.0, stroke)
    return np.concatenate(ts), X, {"nfev": nfev}


def baseline_simulation(params: Any, scenario: Any) -> tuple[np.ndarray, np.ndarray]:
    """The whole baseline run: the model's context, the LSODA integration, the output grid."""
    ctx = make_context(params, scenario)
    t, X, _ = run_baseline(ctx, time_grid(scenario.t_end))
    return t, X
