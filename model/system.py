"""The whole servo valve as an ODE with end-stop events, and :func:`simulate`.

State ``x = [p2, y, v, xi, i]``: chamber pressure (Pa abs), stroke (m), piston velocity (m/s), the
integral of the angle error (rad s, closed loop with ki > 0) and the armature current (A, with the
armature lag on).

End stops hold: the integration runs in segments. Off the stops the full Eq. 9 applies and a
terminal event stops the segment when the piston reaches y = 0 or y = stroke; the impact is
inelastic (v = 0). On a stop the mechanical states are frozen and only the pneumatics (and the
controller) evolve, until the net force away from the stop exceeds the static friction (a second
event). The piston therefore never passes through a stop, and no stiff contact spring is needed.
The smooth friction (tanh with a 5 mm/s scale) keeps the equations stiff (a pole near -5e3 1/s).

Two integrators run the same hybrid logic. The default, ``Rodas4``, is the compiled path of
:mod:`model.compiled` (numba twins of the component functions, tested against them, and a RODAS4
Rosenbrock integrator): a 3 s run takes about a millisecond. ``LSODA``, ``Radau``, ``BDF``,
``RK45`` and ``DOP853`` step scipy's integrators over :func:`rhs`, the reference form (the
accuracy tests compare the two).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import cached_property, lru_cache
from typing import Any

import numpy as np
from scipy.integrate import BDF, DOP853, LSODA, RK45, Radau
from scipy.optimize import brentq

from . import compiled
from .actuator import acceleration, drive_force, holding_pressure, static_friction, static_opening
from .aero import load_force, load_torque
from .flow import gap_for_pressure, q_in, q_out, static_pressure
from .linkage import check_assembly, dy_dtheta, y_of_theta
from .metrics import step_metrics
from .params import ServoParams
from .results import METRIC_SERIES, SimResult
from .scenario import Profile, Scenario
from .torque_motor import armature_rate, current_for_gap, gap

STATES = ("p2", "y", "v", "xi", "i")
FREE, LOW, HIGH = 0, 1, 2
_N_TABLE = 2001


class ModelError(ValueError):
    """A request the model cannot honour: unreachable target, impossible geometry, a run that
    failed or exceeded its wall-time budget. The message says why."""


@dataclass(frozen=True)
class Context:
    """Everything precomputed once per run: tables of the linkage inverse and the feed-forward."""

    p: ServoParams
    sc: Scenario
    stroke: float
    theta_grid: np.ndarray
    y_grid: np.ndarray
    iff_grid: np.ndarray
    f_static: float
    i_ff_target: float

    def theta(self, y: Any) -> Any:
        """Plate opening for stroke y (interpolated linkage inverse, exact at the table points)."""
        return np.interp(y, self.y_grid, self.theta_grid)

    def feedforward(self, theta_sp: Any) -> Any:
        """Static current (A) holding theta_sp; clipped to 0..i_max where out of reach."""
        return np.interp(theta_sp, self.theta_grid, self.iff_grid)

    @cached_property
    def packed(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The compiled path's parameter vector and profile table (:func:`compiled.pack`), once."""
        return compiled.pack(self)


def feedforward_current(theta: Any, p: ServoParams) -> Any:
    """Current (A) that statically holds opening theta against spring, preload and load.

    holding pressure (Eq. 9 at rest) -> gap (Q1 = Q2) -> current (Eq. 1). NaN where the current
    would lie outside 0..i_max.
    """
    return current_for_gap(gap_for_pressure(holding_pressure(theta, p), p), p)


def _profile_value(pr: Profile, t: Any) -> Any:
    t = np.asarray(t, dtype=float)
    if pr.shape == "ramp":
        if pr.duration <= 0:
            return np.where(t >= pr.t0, pr.end, pr.start)
        return pr.start + (pr.end - pr.start) * np.clip((t - pr.t0) / pr.duration, 0.0, 1.0)
    if pr.shape == "sine":
        return np.where(
            t >= pr.t0,
            pr.offset + pr.amplitude * np.sin(2 * np.pi * pr.frequency * (t - pr.t0)),
            pr.offset,
        )
    return np.interp(t, pr.times, pr.values)


@lru_cache(maxsize=256)
def _tables(p: ServoParams) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float, float]:
    """The linkage-inverse and feed-forward tables of one parameter set, p2 at 0 mA, the stroke
    and the static friction.

    They depend on the parameters only, so they are cached (ServoParams is frozen): a repeated
    or interactive run with the same parameters skips them. The arrays are read-only.
    """
    check_assembly(p)
    theta_grid = np.linspace(0.0, p.theta_max, _N_TABLE)
    y_grid = np.asarray(y_of_theta(theta_grid, p))
    raw = feedforward_current(theta_grid, p)
    # out of reach below (the nozzle cannot vent enough: 0 mA) or above (i_max)
    ph = holding_pressure(theta_grid, p)
    # static_pressure's compiled twin: the same bisection, microseconds instead of milliseconds
    p_lo = float(compiled.static_pressure(float(gap(0.0, p)), compiled.pack_params(p)))
    iff = np.where(np.isnan(raw), np.where(ph <= p_lo, 0.0, p.i_max), raw)
    for a in (theta_grid, y_grid, iff):
        a.flags.writeable = False
    return theta_grid, y_grid, iff, p_lo, p.stroke_eff, float(static_friction(p))


@lru_cache(maxsize=1024)
def _ff_target(p: ServoParams, target: float) -> float:
    return float(feedforward_current(target, p))


def make_context(p: ServoParams, sc: Scenario) -> Context:
    """Check that the run is possible and precompute its tables (raises :class:`ModelError`)."""
    try:
        theta_grid, y_grid, iff, p_lo, stroke, f_static = _tables(p)
    except ValueError as exc:
        raise ModelError(str(exc)) from None
    i_target = float("nan")
    if sc.kind in ("feedforward_step", "angle_step"):
        i_target = _ff_target(p, float(sc.target))
        if np.isnan(i_target):
            p_hold = float(holding_pressure(sc.target, p))
            p_hi = float(compiled.static_pressure(float(gap(p.i_max, p)), compiled.pack_params(p)))
            tdeg = np.rad2deg(sc.target)
            raise ModelError(
                f"target = {tdeg:g} deg cannot be held within 0 .. {p.i_max * 1e3:g} mA: it needs "
                f"p2 = {(p_hold - p.p0) / 1e3:.1f} kPa gauge, and the valve gives "
                f"{(p_lo - p.p0) / 1e3:.1f} .. {(p_hi - p.p0) / 1e3:.1f} kPa gauge"
            )
    return Context(p, sc, stroke, theta_grid, y_grid, iff, f_static, i_target)


def command(t: Any, x: Any, ctx: Context) -> tuple[Any, Any, Any]:
    """Commanded current (A), setpoint (rad) and integrator rate at time(s) t and state(s) x.

    Vectorised: t of shape (n,) with x of shape (5, n) evaluates a whole run at once.
    Closed loop: ``i = clip(i_ff(sp) + kp e + ki xi - kd dtheta/dt, 0, i_max)``, e = sp - theta;
    the integrator stops while the current saturates in the direction of the error (clamping
    anti-windup).
    """
    sc, p = ctx.sc, ctx.p
    t = np.asarray(t, dtype=float)
    before = t < sc.t_step
    if sc.kind == "feedforward_step":
        i = np.where(before, sc.initial_current, ctx.i_ff_target)
        return i, np.full_like(t, sc.target), np.zeros_like(t)
    if sc.kind == "current_step":
        i = np.where(before, sc.initial_current, float(sc.current or 0.0))
        return i, np.full_like(t, np.nan), np.zeros_like(t)
    if not sc.closed_loop:
        assert sc.profile is not None
        return _profile_value(sc.profile, t), np.full_like(t, np.nan), np.zeros_like(t)
    sp = np.full_like(t, sc.target) if sc.kind == "angle_step" else _profile_value(sc.profile, t)  # type: ignore[arg-type]
    y, v, xi = x[1], x[2], x[3]
    theta = ctx.theta(y)
    e = sp - theta
    c = sc.controller
    ff = ctx.feedforward(sp) if c.feedforward else 0.0
    u = ff + c.kp * e + c.ki * xi - c.kd * v / dy_dtheta(theta, p)
    i = np.clip(u, 0.0, p.i_max)
    windup = ((u >= p.i_max) & (e > 0)) | ((u <= 0.0) & (e < 0))
    dxi = np.where(windup | (c.ki == 0.0), 0.0, e)
    if sc.kind == "angle_step":
        i = np.where(before, sc.initial_current, i)
        dxi = np.where(before, 0.0, dxi)
    return i, sp, dxi


def rhs(t: float, x: np.ndarray, ctx: Context, mode: int) -> np.ndarray:
    r"""Right-hand side dx/dt of the servo valve.

    Chamber, isothermal fixed volume (the paper, Eq. 7): :math:`\dot p_2 = \frac{R T_2}{V}(Q_1 - Q_2)`.
    Polytropic, growing volume (extension):
    :math:`\dot p_2 = \frac{n R T_2}{V + A_1 y}(Q_1 - Q_2) - \frac{n p_2 A_1 \dot y}{V + A_1 y}`.
    Piston: Eq. 9 (:func:`model.actuator.acceleration`), frozen on a stop.
    """
    p = ctx.p
    p2, y, v, _xi, ia = x
    i_cmd, _sp, dxi = command(t, x, ctx)
    i_coil = ia if p.tau_tm > 0 else i_cmd
    x1 = gap(i_coil, p)
    net = q_in(p2, p) - q_out(p2, x1, p)
    if p.chamber == "isothermal":
        dp2 = p.R * p.T2 / p.V * net
    else:
        vol = p.V + p.A1 * y
        dp2 = p.n_poly * (p.R * p.T2 * net - p2 * p.A1 * v) / vol
    if mode == FREE:
        dy, dv = v, acceleration(p2, y, v, ctx.theta(y), p)
    else:
        dy, dv = 0.0, 0.0
    di = armature_rate(ia, i_cmd, p)
    return np.array([dp2, dy, dv, dxi, di], dtype=float)


def _net_drive(x: np.ndarray, ctx: Context) -> float:
    return float(drive_force(x[0], x[1], ctx.theta(x[1]), ctx.p))


def _mode_at_rest(x: np.ndarray, ctx: Context) -> int:
    """The mode of a piston at rest at state x (on a stop it stays unless forces overcome friction)."""
    if x[1] <= 0.0 and _net_drive(x, ctx) <= ctx.f_static:
        return LOW
    if x[1] >= ctx.stroke and -_net_drive(x, ctx) <= ctx.f_static:
        return HIGH
    return FREE


def initial_state(ctx: Context) -> np.ndarray:
    """Unpressurised (p2 = p0, closed stop) or the static balance at the initial current."""
    p, sc = ctx.p, ctx.sc
    if sc.start == "unpressurised":
        return np.array([p.p0, 0.0, 0.0, 0.0, sc.initial_current])
    p2 = float(static_pressure(gap(sc.initial_current, p), p))
    th = float(static_opening(p2, p))
    return np.array([p2, float(y_of_theta(th, p)), 0.0, 0.0, sc.initial_current])


def _events(ctx: Context, mode: int) -> list[Callable[..., float]]:
    if mode == FREE:

        def hit_low(t: float, x: np.ndarray) -> float:
            return float(x[1])

        def hit_high(t: float, x: np.ndarray) -> float:
            return float(x[1] - ctx.stroke)

        hit_low.terminal, hit_low.direction = True, -1  # type: ignore[attr-defined]
        hit_high.terminal, hit_high.direction = True, 1  # type: ignore[attr-defined]
        return [hit_low, hit_high]
    sign = 1.0 if mode == LOW else -1.0

    def release(t: float, x: np.ndarray) -> float:
        return sign * _net_drive(x, ctx) - ctx.f_static

    release.terminal, release.direction = True, 1  # type: ignore[attr-defined]
    return [release]


@lru_cache(maxsize=64)
def time_grid(t_end: float, n_points: int | None = None, dt: float | None = None) -> np.ndarray:
    """The output grid: ``n_points`` samples (default 601) or a step ``dt``, both ends included.

    Cached (the same few grids serve most runs), so the array is read-only.
    """
    if dt is not None:
        n = round(t_end / dt) + 1
        grid = np.linspace(0.0, (n - 1) * dt, n)
    else:
        grid = np.linspace(0.0, t_end, 601 if n_points is None else n_points)
    grid.flags.writeable = False
    return grid


_METHODS = {"LSODA": LSODA, "Radau": Radau, "BDF": BDF, "RK45": RK45, "DOP853": DOP853}
CHUNK_SAMPLES = 50  # samples per yielded chunk (a chunk also ends at the end of the run)


def _crossed(g0: float, g1: float, direction: int) -> bool:
    """scipy's rule: a zero crossing from g0 to g1 in ``direction`` (+1 up, -1 down)."""
    up = g0 <= 0 <= g1
    down = g0 >= 0 >= g1
    return up if direction > 0 else down


def integrate_iter(
    ctx: Context, t_eval: np.ndarray, events: list[dict[str, Any]], stats: dict[str, Any]
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Integrate the hybrid system, yielding ``(t, X)`` chunks of the output grid as the
    integrator passes them (X has shape (5, n)). End-stop contacts and releases are appended to
    ``events``, solver statistics to ``stats``.

    The integrator (scipy's LSODA by default) is stepped directly; samples come from its dense
    output, events are located on it with Brent's method, so the samples do not depend on how
    they are chunked.
    """
    sv = ctx.sc.solver
    atol = np.array([sv.atol[s] for s in STATES])
    x = initial_state(ctx)
    mode = _mode_at_rest(x, ctx)
    t0, t_end = 0.0, float(t_eval[-1])
    deadline = None if sv.max_wall_time is None else time.monotonic() + sv.max_wall_time
    nfev = segments = stalls = 0
    k = 0  # next output sample
    buf_t: list[float] = []
    buf_x: list[np.ndarray] = []

    def emit(upto: float, dense: Any, exact: tuple[float, np.ndarray] | None = None) -> None:
        """Buffer the output samples up to ``upto`` from the dense output (or the exact state)."""
        nonlocal k
        while k < len(t_eval) and t_eval[k] <= upto:
            tk = float(t_eval[k])
            xk = exact[1] if exact is not None and (dense is None or tk == exact[0]) else dense(tk)
            buf_t.append(tk)
            buf_x.append(np.asarray(xk, dtype=float))
            k += 1

    def flush(force: bool = False) -> tuple[np.ndarray, np.ndarray] | None:
        if buf_t and (force or len(buf_t) >= CHUNK_SAMPLES):
            X = np.array(buf_x).T
            X[1] = np.clip(X[1], 0.0, ctx.stroke)
            out = (np.array(buf_t), X)
            buf_t.clear()
            buf_x.clear()
            return out
        return None

    while t0 < t_end:
        segments += 1
        if segments > 2000 or stalls > 50:
            raise ModelError(
                "the piston chatters on an end stop (too many contacts); tighten the solver "
                "tolerances or change the friction"
            )
        seg_mode = mode

        def fun(t: float, xx: np.ndarray, _m: int = seg_mode) -> np.ndarray:
            return rhs(t, xx, ctx, _m)

        options: dict[str, Any] = {"rtol": sv.rtol, "atol": atol}
        if sv.max_step is not None:
            options["max_step"] = sv.max_step
        solver = _METHODS[sv.method](fun, t0, x, t_end, **options)
        evs = _events(ctx, mode)
        emit(t0, None, (t0, x.copy()))
        g = [e(t0, x) for e in evs]
        hit = None
        while solver.status == "running":
            t_old = solver.t
            solver.step()
            if solver.status == "failed":
                raise ModelError(f"the integrator failed at t = {solver.t:.4g} s: {solver.message}")
            if deadline is not None and time.monotonic() > deadline:
                raise ModelError(
                    f"the run exceeded its wall-time budget of {sv.max_wall_time:g} s at t = {solver.t:.4g} s"
                )
            dense = solver.dense_output()
            g_new = [e(solver.t, solver.y) for e in evs]
            roots = []
            for j, e in enumerate(evs):
                if _crossed(g[j], g_new[j], e.direction):  # type: ignore[attr-defined]
                    if g[j] == 0.0:
                        roots.append((t_old, j))
                    else:
                        tr = brentq(lambda tt, _e=e, _d=dense: _e(tt, _d(tt)), t_old, solver.t, xtol=1e-12)
                        roots.append((tr, j))
            g = g_new
            if roots:
                hit = min(roots)
                emit(hit[0], dense)
                break
            emit(solver.t, dense, (solver.t, solver.y.copy()))
            chunk = flush()
            if chunk is not None:
                yield chunk
        nfev += solver.nfev
        if hit is None:
            break
        te, which = hit
        xe = np.asarray(dense(te), dtype=float).copy()
        stalls = stalls + 1 if te - t0 < 1e-9 else 0
        if mode == FREE:
            xe[1] = 0.0 if which == 0 else ctx.stroke
            xe[2] = 0.0
            mode = _mode_at_rest(xe, ctx)
            events.append({"t": te, "event": "closed stop" if which == 0 else "open stop"})
        else:
            events.append({"t": te, "event": "leaves closed stop" if mode == LOW else "leaves open stop"})
            mode = FREE
        t0, x = te, xe
    chunk = flush(force=True)
    if chunk is not None:
        yield chunk
    stats.update(nfev=int(nfev), segments=segments, method=sv.method)


_COMPILED_STATUS = {
    compiled.ST_FAILED: "the step size fell below the resolution of t",
    compiled.ST_MAXSTEPS: "too many steps",
}


def integrate_iter_compiled(
    ctx: Context,
    t_eval: np.ndarray,
    events: list[dict[str, Any]],
    stats: dict[str, Any],
    chunk: int = CHUNK_SAMPLES,
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """:func:`integrate_iter` on the compiled path (RODAS4 over the numba twins).

    Each chunk holds at least ``chunk`` samples (the integrator stops after a whole step) and the
    run resumes exactly where it stopped, so the samples do not depend on ``chunk``.
    """
    sv = ctx.sc.solver
    atol = np.array([sv.atol[s] for s in STATES])
    x = initial_state(ctx)
    P = ctx.packed[0]
    run = compiled.CompiledRun(ctx, x, compiled.mode_at_rest(x, P, ctx.theta_grid, ctx.y_grid), t_eval, atol)
    deadline = None if sv.max_wall_time is None else time.monotonic() + sv.max_wall_time
    if deadline is not None:
        chunk = min(chunk, 2000)  # look at the clock now and then
    n_events = 0
    while not run.done:
        t, X = run.advance(chunk)
        new = run.events()
        events.extend(new[n_events:])
        n_events = len(new)
        status = run.status
        t_now = float(run.S[compiled.S_T])
        if status == compiled.ST_CHATTER:
            raise ModelError(
                "the piston chatters on an end stop (too many contacts); tighten the solver "
                "tolerances or change the friction"
            )
        if status in _COMPILED_STATUS:
            raise ModelError(f"the integrator failed at t = {t_now:.4g} s: {_COMPILED_STATUS[status]}")
        if deadline is not None and time.monotonic() > deadline:
            raise ModelError(
                f"the run exceeded its wall-time budget of {sv.max_wall_time:g} s at t = {t_now:.4g} s"
            )
        if t.size:
            X = X.copy()
            X[1] = np.clip(X[1], 0.0, ctx.stroke)
            yield t, X
    stats.update(run.stats(), method="Rodas4")


def advance(
    ctx: Context, x: np.ndarray, mode: int, t0: float, t1: float, h: float | None = None
) -> tuple[np.ndarray, int, list[dict[str, Any]], float]:
    """Advance a hybrid state from ``t0`` to ``t1`` on the compiled path (live sessions).

    Returns ``(x, mode, events, h)``: the state at t1 (stroke clipped to the stops), the segment
    mode there (``FREE``, ``LOW``, ``HIGH``), the end-stop events on the way and the step size
    to pass as ``h`` to the next call (so a run of short calls does not restart from tiny steps).
    Raises :class:`ModelError` as :func:`simulate` does.
    """
    sv = ctx.sc.solver
    atol = np.array([sv.atol[s] for s in STATES])
    run = compiled.CompiledRun(ctx, x, mode, np.array([t0, t1]), atol, t0=t0)
    if h is not None and h > 0:
        run.S[compiled.S_H] = h
    run.advance(2)
    status = run.status
    if status == compiled.ST_CHATTER:
        raise ModelError("the piston chatters on an end stop (too many contacts)")
    if status in _COMPILED_STATUS:
        raise ModelError(
            f"the integrator failed at t = {run.S[compiled.S_T]:.4g} s: {_COMPILED_STATUS[status]}"
        )
    x_new = run.x.copy()
    x_new[1] = min(max(x_new[1], 0.0), ctx.stroke)
    if not np.all(np.isfinite(x_new)):
        raise ModelError("the run produced non-finite values; check the parameters and tolerances")
    return x_new, int(run.J[compiled.J_MODE]), run.events(), float(run.S[compiled.S_H])


def warm_up() -> None:
    """Run a short simulation so that the compiled code is loaded (or compiled and cached).

    The compiled functions are cached on disk (numba ``cache=True``): a process that finds the
    cache loads them in a fraction of a second, one that does not compiles them (20-25 s).
    A server calls this at start-up so that its first request does not pay either.
    """
    simulate(ServoParams(), Scenario(kind="angle_step", t_end=0.05))


def series_of(t: np.ndarray, X: np.ndarray, ctx: Context) -> dict[str, np.ndarray]:
    """Every named series from the states, evaluated with the same functions as the ODE."""
    p = ctx.p
    p2, y, v = X[0], X[1], X[2]
    theta = ctx.theta(y)
    i_cmd, sp, _ = command(t, X, ctx)
    i_coil = X[4] if p.tau_tm > 0 else np.asarray(i_cmd, dtype=float)
    x1 = gap(i_coil, p)
    return {
        "p2": p2,
        "Q1": np.asarray(q_in(p2, p)),
        "Q2": np.asarray(q_out(p2, x1, p)),
        "gap": np.asarray(x1),
        "current": np.asarray(i_coil, dtype=float) * np.ones_like(t),
        "y": y,
        "v": v,
        "theta": theta,
        "F": np.asarray(load_force(theta, p)),
        "M": np.asarray(load_torque(theta, p)),
        "setpoint": np.asarray(sp, dtype=float) * np.ones_like(t),
    }


def series_compiled(t: np.ndarray, X: np.ndarray, ctx: Context) -> dict[str, np.ndarray]:
    """:func:`series_of` by its compiled twin (the same series, tested against it)."""
    P, times, values = ctx.packed
    out = np.empty((8, t.size))
    compiled.series_into(
        np.ascontiguousarray(t, dtype=float), np.ascontiguousarray(X, dtype=float), P,
        ctx.theta_grid, ctx.y_grid, ctx.iff_grid, times, values, out,
    )  # fmt: skip
    q1, q2, x1, current, theta, f, m, sp = out
    return {
        "p2": X[0], "Q1": q1, "Q2": q2, "gap": x1, "current": current, "y": X[1], "v": X[2],
        "theta": theta, "F": f, "M": m, "setpoint": sp,
    }  # fmt: skip


def _check_finite(series: dict[str, np.ndarray]) -> None:
    """Never NaN silently: a run whose states left the finite numbers is an error."""
    if not all(np.all(np.isfinite(series[k])) for k in ("p2", "y", "v")):
        raise ModelError("the run produced non-finite values; check the parameters and tolerances")


class Simulation:
    """One run, consumed chunk by chunk as the integrator advances (for streaming), or whole.

    >>> run = Simulation(ServoParams(), Scenario(t_end=0.5))
    >>> sum(len(c["t"]) for c in run)
    601
    >>> round(run.result().metrics["p2"].final_value)  # doctest: +SKIP
    """

    def __init__(
        self,
        params: ServoParams | None = None,
        scenario: Scenario | None = None,
        *,
        n_points: int | None = None,
        dt: float | None = None,
        t_eval: Any = None,
    ) -> None:
        self.params = ServoParams() if params is None else params
        self.scenario = Scenario() if scenario is None else scenario
        self.ctx = make_context(self.params, self.scenario)
        self.t_eval = (
            np.asarray(t_eval, dtype=float)
            if t_eval is not None
            else time_grid(self.scenario.t_end, n_points, dt)
        )
        self.events: list[dict[str, Any]] = []
        self.stats: dict[str, Any] = {}
        self._t: list[np.ndarray] = []
        self._x: list[np.ndarray] = []
        self._compiled = self.scenario.solver.method == "Rodas4"
        self._started = False
        self._iter = self._raw(CHUNK_SAMPLES)

    def _raw(self, chunk: int) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        if self._compiled:
            return integrate_iter_compiled(self.ctx, self.t_eval, self.events, self.stats, chunk)
        return integrate_iter(self.ctx, self.t_eval, self.events, self.stats)

    def __iter__(self) -> Iterator[dict[str, np.ndarray]]:
        """Yield chunks ``{"t": ..., "p2": ..., ...}`` of every series (SI)."""
        self._started = True
        series_fn = series_compiled if self._compiled else series_of
        for t, X in self._iter:
            series = series_fn(t, X, self.ctx)
            _check_finite(series)
            self._t.append(t)
            self._x.append(X)
            yield {"t": t, **series}

    def result(self) -> SimResult:
        """The whole run (integrating whatever has not been consumed yet), with metrics."""
        if not self._started:
            # nobody streams: one chunk (the samples are the same, see integrate_iter_compiled)
            self._started = True
            self._iter = self._raw(max(len(self.t_eval), 1))
        for t, X in self._iter:
            self._t.append(t)
            self._x.append(X)
        t = np.concatenate(self._t)
        X = np.concatenate(self._x, axis=1)
        series = (series_compiled if self._compiled else series_of)(t, X, self.ctx)
        _check_finite(series)
        metrics = {k: step_metrics(t, series[k], t_step=self.scenario.t_step) for k in METRIC_SERIES}
        return SimResult(
            t=t,
            series=series,
            metrics=metrics,
            params=self.params,
            scenario=self.scenario,
            events=self.events,
            stats=self.stats,
        )


def iter_simulation(
    params: ServoParams | None = None, scenario: Scenario | None = None, **grid: Any
) -> Simulation:
    """A :class:`Simulation` to iterate over: chunks of samples as the integrator advances.

    The chunks concatenate to exactly the series of :func:`simulate` for the same inputs.
    """
    return Simulation(params, scenario, **grid)


def simulate(
    params: ServoParams | None = None,
    scenario: Scenario | None = None,
    *,
    n_points: int | None = None,
    dt: float | None = None,
    t_eval: Any = None,
) -> SimResult:
    """Simulate the servo valve.

    Parameters
    ----------
    params : ServoParams, optional
        Defaults to the ``paper`` preset.
    scenario : Scenario, optional
        Defaults to the paper's ``feedforward_step`` to 80 deg over 3 s, unpressurised start.
    n_points, dt, t_eval : optional
        The output grid: ``n_points`` samples over 0..t_end (default 601), a step ``dt``, or
        explicit times (increasing, from 0).

    Returns
    -------
    SimResult
        Series t, p2, Q1, Q2, gap, current, y, v, theta, F, M, setpoint, and metrics of p2, y
        and theta. ``r.metrics["p2"].settling_time_2pct`` is the paper's "response time".

    Raises
    ------
    ModelError
        The target cannot be held within 0..i_max, the linkage cannot assemble, or the run failed.

    Examples
    --------
    >>> r = simulate(ServoParams(), Scenario(kind="feedforward_step", target="80 deg", t_end=3.0))
    >>> round(r.metrics["p2"].settling_time_2pct, 2)
    0.63
    """
    return Simulation(params, scenario, n_points=n_points, dt=dt, t_eval=t_eval).result()
