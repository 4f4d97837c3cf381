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
The modes and their events are the tables of :mod:`model.hybrid`; :func:`initial_mode` gives the
mode of a piston at rest, :func:`guard` an event's function.

Two integrators run the same hybrid logic, each in one place. The default, ``Rodas4``, is the
compiled path of :mod:`model.compiled` (numba twins of the component functions, tested against
them, and the RODAS4 integrator of :mod:`model.rodas4`): a 3 s run takes about half a
millisecond. ``LSODA``, ``Radau``, ``BDF``, ``RK45`` and ``DOP853`` step scipy's integrators over
:func:`rhs`, the reference form, in :class:`ScipyRun` (the accuracy tests compare the two).
:func:`simulate` and :func:`iter_simulation` run either from the initial state; :func:`advance`
steps a hybrid state over an interval on either path (live sessions, co-simulation).

Inputs that change during a run
-------------------------------
``Scenario.changes`` steps or ramps parameters (and the current) at onset times, and
:func:`set_inputs` sets inputs from outside between two calls of :func:`advance` (as a step at the
present time): one mechanism, :mod:`model.inputs`, on both paths. The scipy path applies a
change with ``model_copy(update=...)`` (:func:`context_at`), the compiled path with a table of
rows applied to a work copy of its parameter vector (:func:`model.compiled.params_at`), only when
the table is not empty. An onset is a time event: the step across it is computed with the values
before it, the state at the onset comes from its dense output and the integration restarts
there, so a run is identical to the unchanged one up to the onset; a run without changes gives
exactly the numbers it gave before the mechanism existed.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Generator, Iterator
from dataclasses import dataclass, replace
from functools import cached_property, lru_cache
from typing import Any, get_args

import numpy as np
from scipy.integrate import BDF, DOP853, LSODA, RK45, Radau
from scipy.optimize import brentq

from . import compiled, kinds
from .actuator import acceleration, drive_force, holding_pressure, static_friction, static_opening
from .aero import piston_load
from .faults import HEALTHY, HEALTHY_INPUTS, FaultInputs, check_targets
from .flow import gap_for_pressure, q_in, q_leak, q_out, static_pressure
from .hybrid import (
    EVENT_TOL,
    EVENTS,
    FREE,
    HIGH,  # noqa: F401 (the mode numbers, re-exported)
    LOW,  # noqa: F401
    MAX_SEGMENTS,
    MAX_STALLS,
    MODES,
    REST,
    STALL_TIME,
    STICK_BAND,
    events_of,
)
from .inputs import SCENARIO_INPUTS, Change, Schedule, schedule
from .linkage import check_assembly, dy_dtheta, y_of_theta
from .memo import by_reads
from .metrics import StepMetrics, judge, step_metrics
from .params import ServoParams, error_line
from .results import METRIC_SERIES, SimResult, with_derived
from .scenario import COMPILED_METHOD, Profile, Scenario, SolverMethod
from .torque_motor import armature_rate, current_for_gap, gap
from .types import FloatArray

STATES = ("p2", "y", "v", "xi", "i")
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
    ff: FeedForward
    f_static: float
    i_ff_target: float
    fault: FaultInputs = HEALTHY_INPUTS  # the faults' plant inputs in effect (model.faults)

    def theta(self, y: Any) -> Any:
        """Plate opening for stroke y (interpolated linkage inverse, exact at the table points)."""
        return np.interp(y, self.y_grid, self.theta_grid)

    @property
    def iff_grid(self) -> np.ndarray:
        """The feed-forward table over :attr:`theta_grid` (built on first use)."""
        return self.ff.grid

    @property
    def iff_table(self) -> np.ndarray:
        """The table the compiled path is given: :attr:`iff_grid` where the law's setpoint moves;
        a placeholder for a law with a target, whose feed-forward is the one number
        :attr:`ff_of_target` (the compiled law never reads the table then)."""
        return _NO_TABLE if self.sc.law.has_target else self.ff.grid

    @property
    def ff_of_target(self) -> float:
        """The table's feed-forward at the target, ``interp(target, theta_grid, iff_grid)``."""
        return self.ff.at_target(float(self.sc.target))[0]

    def feedforward(self, theta_sp: Any) -> Any:
        """Static current (A) holding theta_sp, from the table; clipped to 0..i_max where out of
        reach. A law with a target holds its setpoint there: :attr:`ff_of_target`."""
        if self.sc.law.has_target:
            return np.full_like(np.asarray(theta_sp, dtype=float), self.ff_of_target)
        return np.interp(theta_sp, self.theta_grid, self.ff.grid)

    @cached_property
    def packed(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The compiled path's parameter vector and profile table (:func:`compiled.pack`), once."""
        return compiled.pack(self)

    @cached_property
    def schedule(self) -> Schedule:
        """The run's changes (:mod:`model.inputs`), as both paths apply them."""
        return schedule(self.p, self.sc)

    @cached_property
    def variants(self) -> dict[tuple[tuple[str, float], ...], Context]:
        """The contexts with changed values (:func:`context_at`), made once each."""
        return {}

    @cached_property
    def packed_schedule(self) -> tuple[np.ndarray, np.ndarray]:
        """The compiled path's table of the changes and its time events (:func:`compiled.pack_schedule`)."""
        return compiled.pack_schedule(self.schedule)


def context_at(ctx: Context, t: float, t_seg: float | None = None) -> Context:
    """The context with the run's changes applied at time t, in the segment that began at
    ``t_seg`` (default t): the parameters by ``model_copy(update=...)``, the static friction
    with them; the tables (linkage, feed-forward) stay those of the run's start. ``ctx`` itself
    where nothing has changed."""
    values = ctx.schedule.values_at(t, t if t_seg is None else t_seg)
    if not values:
        return ctx
    key = tuple(sorted(values.items()))
    out = ctx.variants.get(key)
    if out is None:
        params = {k: v for k, v in values.items() if k not in SCENARIO_INPUTS and k not in HEALTHY}
        inputs = {k: v for k, v in values.items() if k in SCENARIO_INPUTS}
        plant = {k: v for k, v in values.items() if k in HEALTHY}
        p = ctx.p.model_copy(update=params) if params else ctx.p
        sc = ctx.sc.model_copy(update=inputs) if inputs else ctx.sc
        fault = replace(ctx.fault, **plant) if plant else ctx.fault
        out = ctx.variants[key] = replace(ctx, p=p, sc=sc, f_static=float(static_friction(p)), fault=fault)
    return out


def set_inputs(ctx: Context, t: float, **values: Any) -> Context:
    """``ctx`` with inputs set from outside at time t (a co-simulation between two calls of
    :func:`advance`): each becomes a step change at t (:mod:`model.inputs`) that replaces the
    input's earlier and later changes. Values are SI or strings with units, validated.

    >>> ctx = make_context(ServoParams(), Scenario(kind="current_step", current="10 mA"))
    >>> round(set_inputs(ctx, 0.5, p1="150 kPa", current="20 mA").schedule.values_at(1, 1)["p1"])
    150000
    """
    kept = [c for c in ctx.sc.changes if c.param not in values]
    new = [Change(param=k, at=t, to=v) for k, v in values.items()]
    try:
        sc = Scenario.model_validate({**ctx.sc.model_dump(), "changes": [*kept, *new]})
    except ValueError as exc:
        raise ModelError(error_line(exc)) from None
    return replace(ctx, sc=sc)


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


def _profile_rate(pr: Profile, t: float) -> float:
    """The time derivative of :func:`_profile_value` at one time (the right derivative at a
    table's or a ramp's corner, 0 where the profile is flat)."""
    if pr.shape == "ramp":
        inside = pr.duration > 0 and pr.t0 <= t < pr.t0 + pr.duration
        return (pr.end - pr.start) / pr.duration if inside else 0.0
    if pr.shape == "sine":
        w = 2 * math.pi * pr.frequency
        return pr.amplitude * w * math.cos(w * (t - pr.t0)) if t >= pr.t0 else 0.0
    j = int(np.searchsorted(pr.times, t, side="right")) - 1
    if j < 0 or j >= len(pr.times) - 1:
        return 0.0
    return (pr.values[j + 1] - pr.values[j]) / (pr.times[j + 1] - pr.times[j])


def _compiled_ready() -> bool:
    """Whether this process has the compiled twins that the tables use (compiled or loaded)."""
    twins = (
        compiled.static_pressure,
        compiled.feedforward_into,
        compiled.feedforward_at,
        compiled.derive_into,
    )
    return all(f.overloads for f in twins)


def _static_p(x1: float, p: ServoParams, fast: bool) -> float:
    """p2 at one gap: static_pressure's compiled twin (the same bisection, microseconds instead of
    milliseconds) once it is in this process, else the reference. A server serves the reference
    path while the compiled one compiles elsewhere: nothing of it must wait for a compile."""
    if fast:
        return float(compiled.static_pressure(x1, compiled._pack_params_cached(p)))
    return float(static_pressure(x1, p))


def _tables(p: ServoParams) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float, float]:
    """The linkage-inverse and feed-forward tables of one parameter set, p2 at 0 mA, the stroke
    and the static friction.

    They depend on the parameters only, so they are cached (ServoParams is frozen): a repeated
    or interactive run with the same parameters skips them. The part that depends on the
    mechanics alone (:func:`_linkage_tables`) is cached on the fields it reads, so a study that
    changes the supply, the temperature or the orifices builds only the flow part again. The
    arrays are read-only. A run builds the feed-forward table only when its law reads it
    (:class:`FeedForward`).
    """
    return _tables_of(p, _compiled_ready())


@by_reads(maxsize=256)
def _linkage_tables(p: ServoParams) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """The opening grid, the stroke and the holding pressure at each opening, and the stroke's
    end: the mechanics' part of :func:`_tables` (checks that the linkage assembles)."""
    check_assembly(p)
    theta_grid = np.linspace(0.0, p.theta_max, _N_TABLE)
    y_grid = np.asarray(y_of_theta(theta_grid, p))
    ph = np.asarray(holding_pressure(theta_grid, p))
    for a in (theta_grid, y_grid, ph):
        a.flags.writeable = False
    return theta_grid, y_grid, ph, p.stroke_eff


def _p_lo(p: ServoParams, fast: bool) -> float:
    """p2 at 0 mA (the lowest pressure the valve gives)."""
    return _static_p(float(gap(0.0, p)), p, fast)


def _ff_raw(ph: np.ndarray, p: ServoParams, fast: bool) -> np.ndarray:
    """The current (A) that holds each pressure of ``ph`` statically (Eq. 1 of the gap of
    Q1 = Q2; NaN out of reach, which :func:`_clipped` clips): the compiled twin once it is in this
    process (microseconds, where numpy's many small operations cost a tenth of a millisecond for a
    few points), else the reference. The twin works element by element, so a few points give
    exactly the table's values there."""
    if fast:
        out = np.empty(ph.shape)
        # a writable copy: one compiled signature for the tables' read-only arrays and any other
        compiled.feedforward_into(np.array(ph, dtype=float), compiled._pack_params_cached(p), out)
        return out
    return np.asarray(current_for_gap(gap_for_pressure(ph, p), p), dtype=float)


def _clipped(
    raw: np.ndarray, ph: np.ndarray, p: ServoParams, fast: bool, p_lo: float | None = None
) -> np.ndarray:
    """The feed-forward currents ``raw`` at holding pressures ``ph`` (:func:`_ff_raw`) with the
    out-of-reach points clipped: 0 mA below the valve's reach (the nozzle cannot vent enough),
    i_max above it. ``p_lo`` (p2 at 0 mA) is computed only if a point needs it and it is not given."""
    if not np.isnan(raw).any():
        return raw
    p_lo = _p_lo(p, fast) if p_lo is None else p_lo
    return np.where(np.isnan(raw), np.where(ph <= p_lo, 0.0, p.i_max), raw)


@lru_cache(maxsize=256)
def _tables_of(p: ServoParams, fast: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float, float]:
    theta_grid, y_grid, ph, stroke = _linkage_tables(p)
    p_lo = _p_lo(p, fast)
    iff = _clipped(_ff_raw(ph, p, fast), ph, p, fast, p_lo)  # feedforward_current over the grid
    iff.flags.writeable = False
    return theta_grid, y_grid, iff, p_lo, stroke, float(static_friction(p))


@by_reads(maxsize=1024)
def _holding_at(p: ServoParams, theta: float) -> float:
    return float(holding_pressure(theta, p))


_NO_TABLE = np.zeros(2)  # the table argument of a compiled law that does not read it
_NO_TABLE.flags.writeable = False


class FeedForward:
    """The feed-forward current of one run's parameters, built only as far as the law reads it.

    A law with a target (a step) holds one setpoint, so it needs the table's value there and the
    exact current of the target, not the 2001-point table: :meth:`at_target` computes both from
    the two table points around the target and the target itself (the same functions, element
    by element, as the table; tested equal), a few tenths of a millisecond less for every case
    of a study whose cases change the flow. A law whose setpoint moves reads :attr:`grid`.
    """

    __slots__ = ("_at", "_grid", "fast", "linkage", "p", "ph", "theta_grid")

    def __init__(self, p: ServoParams, fast: bool) -> None:
        self.linkage = _linkage_tables(p)  # (theta_grid, y_grid, ph, stroke); raises if it cannot assemble
        self.theta_grid, _y, self.ph, _stroke = self.linkage
        self.p, self.fast = p, fast
        self._grid: np.ndarray | None = None
        self._at: dict[float, tuple[float, float]] = {}

    @property
    def grid(self) -> np.ndarray:
        """The current (A) at each point of the opening grid, clipped to 0..i_max (read-only)."""
        if self._grid is None:
            self._grid = _tables_of(self.p, self.fast)[2]
        return self._grid

    def at_target(self, target: float) -> tuple[float, float]:
        """``(interp(target, theta_grid, grid), feedforward_current(target))``: the table's value
        at the target (the compiled path's feed-forward) and the exact current that holds it
        (NaN out of reach)."""
        out = self._at.get(target)
        if out is None:
            p, tg = self.p, self.theta_grid
            if self.fast:  # the same chain, in one compiled call (compiled.feedforward_at)
                got = np.empty(2)
                table = _NO_TABLE if self._grid is None else self._grid
                P = compiled._pack_params_cached(p)
                compiled.feedforward_at(float(target), tg, self.ph, _holding_at(p, target), P, table, got)
                out = self._at[target] = (float(got[0]), float(got[1]))
                return out
            j = min(max(int(np.searchsorted(tg, target, side="right")) - 1, 0), tg.size - 2)
            # one pass over the two table points and the target: the chain is element by element
            ph = np.array([self.ph[j], self.ph[j + 1], _holding_at(p, target)])
            raw = _ff_raw(ph, p, self.fast)
            grid = self._grid
            near = grid[j : j + 2] if grid is not None else _clipped(raw[:2], ph[:2], p, self.fast)
            out = self._at[target] = (float(np.interp(target, tg[j : j + 2], near)), float(raw[2]))
        return out


@lru_cache(maxsize=256)
def _feed_forward(p: ServoParams, fast: bool) -> FeedForward:
    """One :class:`FeedForward` per parameter set (a repeated run reuses what it built)."""
    return FeedForward(p, fast)


def make_context(p: ServoParams, sc: Scenario) -> Context:
    """Check that the run is possible and precompute its tables (raises :class:`ModelError`)."""
    fast = _compiled_ready()
    try:
        ff = _feed_forward(p, fast)
    except ValueError as exc:  # the linkage cannot assemble
        raise ModelError(str(exc)) from None
    theta_grid, y_grid, _ph, stroke = ff.linkage
    if not sc.law.has_target:
        ff.grid  # noqa: B018 (a moving setpoint reads the whole table)
    i_target = float("nan")
    if sc.law.has_target:
        i_target = ff.at_target(float(sc.target))[1]
        if np.isnan(i_target):
            p_hold = float(holding_pressure(sc.target, p))
            p_lo, p_hi = _p_lo(p, fast), _static_p(float(gap(p.i_max, p)), p, fast)
            tdeg = np.rad2deg(sc.target)
            raise ModelError(
                f"target = {tdeg:g} deg cannot be held within 0 .. {p.i_max * 1e3:g} mA: it needs "
                f"p2 = {(p_hold - p.p0) / 1e3:.1f} kPa gauge, and the valve gives "
                f"{(p_lo - p.p0) / 1e3:.1f} .. {(p_hi - p.p0) / 1e3:.1f} kPa gauge"
            )
    for f in sc.faults:
        try:
            check_targets(f, p)
        except ValueError as exc:
            raise ModelError(str(exc)) from None
    return Context(p, sc, stroke, theta_grid, y_grid, ff, float(static_friction(p)), i_target)


# --- the command laws (model.kinds.LAWS): each gives the setpoint (rad, NaN for none) and the
# current it sets itself (A; NaN where the PID acts), as arrays over t
def _law_feedforward_step(t: np.ndarray, ctx: Context) -> tuple[Any, Any]:
    sc = ctx.sc
    return np.full_like(t, sc.target), np.where(t < sc.t_step, sc.initial_current, ctx.i_ff_target)


def _law_angle_step(t: np.ndarray, ctx: Context) -> tuple[Any, Any]:
    sc = ctx.sc
    return np.full_like(t, sc.target), np.where(t < sc.t_step, sc.initial_current, np.nan)


def _law_current_step(t: np.ndarray, ctx: Context) -> tuple[Any, Any]:
    sc = ctx.sc
    return np.full_like(t, np.nan), np.where(t < sc.t_step, sc.initial_current, float(sc.current or 0.0))


def _law_profile_current(t: np.ndarray, ctx: Context) -> tuple[Any, Any]:
    assert ctx.sc.profile is not None
    return np.full_like(t, np.nan), _profile_value(ctx.sc.profile, t)


def _law_profile_setpoint(t: np.ndarray, ctx: Context) -> tuple[Any, Any]:
    assert ctx.sc.profile is not None
    return _profile_value(ctx.sc.profile, t), np.full_like(t, np.nan)


def _law_actuator_test(t: np.ndarray, ctx: Context) -> tuple[Any, Any]:
    return np.full_like(t, np.nan), np.zeros_like(t)  # p2 imposed (rhs): the current plays no part


_LAWS: dict[int, Callable[[np.ndarray, Context], tuple[Any, Any]]] = {
    kinds.LAW_FEEDFORWARD_STEP: _law_feedforward_step,
    kinds.LAW_ANGLE_STEP: _law_angle_step,
    kinds.LAW_CURRENT_STEP: _law_current_step,
    kinds.LAW_PROFILE_CURRENT: _law_profile_current,
    kinds.LAW_PROFILE_SETPOINT: _law_profile_setpoint,
    kinds.LAW_ACTUATOR_TEST: _law_actuator_test,
}
if set(_LAWS) != set(range(len(kinds.LAWS))):
    raise RuntimeError("model.system._LAWS must implement every law of model.kinds.LAWS")


def _pid(sp: Any, x: Any, ctx: Context) -> tuple[Any, Any]:
    """The closed-loop current and the integrator rate (clamping anti-windup)."""
    p, c = ctx.p, ctx.sc.controller
    y, v, xi = x[1], x[2], x[3]
    theta = ctx.theta(y)
    e = sp - (theta + ctx.fault.sensor_bias)  # the angle the sensor reports (sensor_bias)
    ff = ctx.feedforward(sp) if c.feedforward else 0.0
    kp, ki, kd = c.gains(sp)  # the scalar gains, or the schedule's at the setpoint
    u = ff + kp * e + ki * xi - kd * v / dy_dtheta(theta, p)
    i = np.clip(u, 0.0, p.i_max)
    windup = ((u >= p.i_max) & (e > 0)) | ((u <= 0.0) & (e < 0))
    return i, np.where(windup | (np.asarray(ki) == 0.0), 0.0, e)


def command(t: Any, x: Any, ctx: Context) -> tuple[Any, Any, Any]:
    """Commanded current (A), setpoint (rad) and integrator rate at time(s) t and state(s) x.

    Vectorised: t of shape (n,) with x of shape (5, n) evaluates a whole run at once.
    The scenario's law (:data:`model.kinds.LAWS`) gives the setpoint and the current where it
    sets it; closed loop, elsewhere ``i = clip(i_ff(sp) + kp e + ki xi - kd dtheta/dt, 0, i_max)``,
    e = sp - theta, the integrator stopped while the current saturates in the direction of the
    error (clamping anti-windup) and where the law sets the current. The gains are the
    controller's at the setpoint (:meth:`model.scenario.Controller.gains`: the scalar gains, or a
    gain schedule's).
    """
    t = np.asarray(t, dtype=float)
    law = ctx.sc.law
    sp, i_set = _LAWS[law.number](t, ctx)
    if not law.closed_loop:
        return i_set, sp, np.zeros_like(t)
    i, dxi = _pid(sp, x, ctx)
    held = ~np.isnan(i_set)
    return np.where(held, i_set, i), sp, np.where(held, 0.0, dxi)


def rhs(t: float, x: np.ndarray, ctx: Context, mode: int) -> np.ndarray:
    r"""Right-hand side dx/dt of the servo valve.

    Chamber, isothermal fixed volume (the paper, Eq. 7): :math:`\dot p_2 = \frac{R T_2}{V}(Q_1 - Q_2)`.
    Adiabatic fixed volume (the paper's "the process is adiabatic"):
    :math:`\dot p_2 = \frac{k R T_2}{V}(Q_1 - Q_2)`, the gas temperature held at T2.
    Polytropic, growing volume (extension):
    :math:`\dot p_2 = \frac{n R T_2}{V + A_1 y}(Q_1 - Q_2) - \frac{n p_2 A_1 \dot y}{V + A_1 y}`.
    Imposed (``actuator_test``): :math:`\dot p_2` is the profile's derivative.
    Piston: Eq. 9 (:func:`model.actuator.acceleration`), frozen on a stop.
    """
    p = ctx.p
    p2, y, v, _xi, ia = x
    i_cmd, _sp, dxi = command(t, x, ctx)
    stuck = ctx.fault.motor_stuck > 0.5
    i_coil = ia if (p.tau_tm > 0 or stuck) else i_cmd
    x1 = gap(i_coil, p)
    net = q_in(p2, p) - q_out(p2, x1, p)
    if ctx.fault.leak_d > 0.0:
        net = net - q_leak(p2, ctx.fault.leak_d, p)
    dp2: Any
    if ctx.sc.law.imposes_p2:
        assert ctx.sc.profile is not None
        dp2 = _profile_rate(ctx.sc.profile, t)
    elif p.chamber == "isothermal":
        dp2 = p.R * p.T2 / p.V * net
    elif p.chamber == "adiabatic":
        dp2 = p.k * p.R * p.T2 / p.V * net
    else:
        vol = p.V + p.A1 * y
        dp2 = p.n_poly * (p.R * p.T2 * net - p2 * p.A1 * v) / vol
    if mode == FREE:
        dy, dv = v, acceleration(p2, y, v, ctx.theta(y), p, ctx.sc.target)
    else:
        dy, dv = 0.0, 0.0
    di = 0.0 if stuck else armature_rate(ia, i_cmd, p)
    return np.array([dp2, dy, dv, dxi, di], dtype=float)


def net_drive(x: np.ndarray, ctx: Context) -> float:
    """The drive force on the piston at state x (:func:`model.actuator.drive_force`)."""
    return float(drive_force(x[0], x[1], ctx.theta(x[1]), ctx.p, ctx.sc.target))


def guard(ev: int, x: np.ndarray, ctx: Context) -> float:
    """Event ``ev``'s function (a row of :data:`model.hybrid.EVENTS`) at state x."""
    e = EVENTS[ev]
    g = e.y * float(x[1])
    if e.net != 0.0:
        g += e.net * net_drive(x, ctx)
    if e.v != 0.0:
        g += e.v * float(x[2]) + e.band * STICK_BAND * ctx.p.v_smooth
    return g + e.stroke * ctx.stroke + e.fstatic * ctx.f_static


def sticks(ctx: Context) -> bool:
    """Whether the friction sticks (the ``sticking`` modes and events of :mod:`model.hybrid`)."""
    return ctx.p.friction == "stick_slip"


def watched(ctx: Context, mode: int) -> tuple[int, ...]:
    """The rows of :data:`model.hybrid.EVENTS` watched in ``mode`` under this run's friction."""
    return tuple(ev for ev in events_of(mode) if sticks(ctx) or not EVENTS[ev].sticking)


def enter(mode: int, x: np.ndarray, ctx: Context) -> None:
    """The reset on entering ``mode`` at an event (in place): under a friction that sticks, a
    ``kick`` mode starts a piston slower than the stick band at the band's edge, in the direction
    of its net force (:mod:`model.hybrid`)."""
    if MODES[mode].kick and sticks(ctx):
        band = STICK_BAND * ctx.p.v_smooth
        if abs(float(x[2])) < band:
            x[2] = band if net_drive(x, ctx) >= 0.0 else -band


def initial_mode(x: np.ndarray, ctx: Context) -> int:
    """The mode of a piston at rest at state x: the first mode of :data:`model.hybrid.MODES` that
    holds it (its rest condition true, none of its events due), else ``FREE``."""
    for m, mode in enumerate(MODES):
        if mode.moves or (mode.sticking and not sticks(ctx)):
            continue
        if mode.rest_y * float(x[1]) + mode.rest_stroke * ctx.stroke > 0.0:
            continue
        if all(guard(ev, x, ctx) <= 0.0 for ev in events_of(m)):
            return m
    return FREE


def initial_state(ctx: Context) -> np.ndarray:
    """Unpressurised (p2 = p0, closed stop) or the static balance at the initial current; p2
    imposed (``actuator_test``): the profile's start, the piston on its closed stop."""
    p, sc = ctx.p, ctx.sc
    if sc.law.imposes_p2:
        assert sc.profile is not None
        return np.array([float(_profile_value(sc.profile, 0.0)), 0.0, 0.0, 0.0, 0.0])
    if sc.start == "unpressurised":
        return np.array([p.p0, 0.0, 0.0, 0.0, sc.initial_current])
    p2 = float(static_pressure(gap(sc.initial_current, p), p))
    th = float(static_opening(p2, p))
    return np.array([p2, float(y_of_theta(th, p)), 0.0, 0.0, sc.initial_current])


def _events(at: Callable[[float], Context], mode: int) -> list[Callable[..., float]]:
    """scipy event functions for the events watched in ``mode`` (terminal, with their direction);
    ``at(t)`` is the context at time t."""
    out = []
    for ev in watched(at(0.0), mode):

        def g(t: float, x: np.ndarray, _ev: int = ev) -> float:
            return guard(_ev, x, at(t))

        g.terminal, g.direction, g.row = True, EVENTS[ev].direction, ev  # type: ignore[attr-defined]
        out.append(g)
    return out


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


_METHODS = {"LSODA": LSODA, "Radau": Radau, "BDF": BDF, "RK45": RK45, "DOP853": DOP853}  # scipy's
if {*_METHODS, COMPILED_METHOD} != set(get_args(SolverMethod)):
    raise RuntimeError("model.system._METHODS and model.scenario.SolverMethod list different methods")
CHUNK_SAMPLES = 50  # samples per yielded chunk (a chunk also ends at the end of the run)
_CHATTER = (
    "the piston chatters on an end stop (too many contacts); tighten the solver tolerances or "
    "change the friction"
)


def _crossed(g0: float, g1: float, direction: int) -> bool:
    """scipy's rule: a zero crossing from g0 to g1 in ``direction`` (+1 up, -1 down)."""
    up = g0 <= 0 <= g1
    down = g0 >= 0 >= g1
    return up if direction > 0 else down


def _atol(ctx: Context) -> np.ndarray:
    return np.array([ctx.sc.solver.atol[s] for s in STATES])


def freeze_armature(x: np.ndarray, t: float, before: Context, after: Context) -> None:
    """A ``motor_stuck`` fault's onset (in place): the armature stays where it is. With the
    armature lag it is the state x[4] already; with the static motor (Eq. 1 follows the command)
    x[4] takes the current that positions it at the onset, and holds it from there."""
    if after.fault.motor_stuck > 0.5 and before.fault.motor_stuck <= 0.5 and after.p.tau_tm <= 0:
        x[4] = float(np.asarray(command(t, x, before)[0]))


class ScipyRun:
    """One hybrid integration on the scipy path (the reference), advanced chunk by chunk.

    The segments, the events and the output samples of this path, and nowhere else: a scipy
    integrator (``method``, default the scenario's) is stepped directly; samples come from its
    dense output and events are located on it with Brent's method, so the samples do not depend
    on how they are chunked. The interface is :class:`model.compiled.CompiledRun`'s:
    ``advance(max_samples)`` returns the next samples ``(t, X)`` (at least ``max_samples`` of
    them, after a whole step, or those up to the end), ``done``, ``x``, ``mode``, ``t``, ``h``,
    ``events()`` and ``stats()``. Raises :class:`ModelError` when the integrator fails, the
    piston chatters or the wall-time ``deadline`` (``time.monotonic()``) passes.
    """

    def __init__(
        self,
        ctx: Context,
        x0: np.ndarray,
        mode0: int,
        t_eval: np.ndarray,
        t0: float = 0.0,
        *,
        method: str | None = None,
        h: float | None = None,
        deadline: float | None = None,
    ) -> None:
        self.ctx, self.t_eval, self.deadline = ctx, t_eval, deadline
        self.method = ctx.sc.solver.method if method is None else method
        self.x, self.mode, self.t, self.h = np.array(x0, dtype=float), mode0, t0, h
        self._h0 = h if h is not None and h > 0 else None
        self.k = 0  # next output sample
        self.nfev = self.segments = self.stalls = 0
        self._breaks = [b for b in ctx.schedule.breaks if b > t0]  # the changes' time events ahead
        self._t_seg = t0  # the last time event passed: the changes with onsets up to it act
        self._events: list[dict[str, Any]] = []
        self._buf_t: list[float] = []
        self._buf_x: list[np.ndarray] = []
        self._steps = self._integrate()
        self.done = False

    def advance(self, max_samples: int) -> tuple[np.ndarray, np.ndarray]:
        while not self.done and len(self._buf_t) < max_samples:
            self.done = next(self._steps, True) is True
        t, X = np.array(self._buf_t), np.array(self._buf_x).T.reshape(len(STATES), -1)
        self._buf_t.clear()
        self._buf_x.clear()
        return t, X

    def events(self) -> list[dict[str, Any]]:
        return self._events

    def stats(self) -> dict[str, int]:
        return {"nfev": int(self.nfev), "segments": self.segments}

    def _ctx(self, t: float) -> Context:
        """The context at time t in the present segment (the run's changes applied)."""
        return context_at(self.ctx, t, self._t_seg)

    def _emit(self, upto: float, dense: Any, exact: tuple[float, np.ndarray] | None = None) -> None:
        """Buffer the output samples up to ``upto`` from the dense output (or the exact state)."""
        t_eval = self.t_eval
        while self.k < len(t_eval) and t_eval[self.k] <= upto:
            tk = float(t_eval[self.k])
            xk = exact[1] if exact is not None and (dense is None or tk == exact[0]) else dense(tk)
            self._buf_t.append(tk)
            self._buf_x.append(np.asarray(xk, dtype=float))
            self.k += 1

    def _solver(self) -> Any:
        ctx, sv = self.ctx, self.ctx.sc.solver
        mode, at = self.mode, self._ctx

        def fun(t: float, xx: np.ndarray) -> np.ndarray:
            return rhs(t, xx, at(t), mode)

        options: dict[str, Any] = {"rtol": sv.rtol, "atol": _atol(ctx)}
        if sv.max_step is not None:
            options["max_step"] = sv.max_step
        if self._h0 is not None:  # a caller's step, for the first segment (a later one starts afresh)
            options["first_step"] = min(self._h0, float(self.t_eval[-1]) - self.t)
            self._h0 = None
        return _METHODS[self.method](fun, self.t, self.x, float(self.t_eval[-1]), **options)

    def _integrate(self) -> Iterator[None]:
        """The segments until the end: yields after each step (the driver of :meth:`advance`)."""
        t_end = float(self.t_eval[-1])
        new_segment = True
        while self.t < t_end:
            if new_segment:  # a hybrid segment (a change's time event continues the segment)
                self.segments += 1
                if self.segments > MAX_SEGMENTS or self.stalls > MAX_STALLS:
                    raise ModelError(_CHATTER)
            end = yield from self._segment()
            if end is None:
                break
            t_hit, row, dense, exact = end
            new_segment = row >= 0
            if new_segment:
                self._terminal_event(t_hit, row, dense)
            else:
                self._time_event(t_hit, dense, exact)

    def _segment(self) -> Generator[None, None, tuple[float, int, Any, Any] | None]:
        """One solver run in the present mode until an event ``(t, row, dense output, None)``, a
        change's time event ``(t, -1, dense output, (t_step_end, x_step_end))``, or the end (None)."""
        solver = self._solver()
        evs = _events(self._ctx, self.mode)
        self._emit(self.t, None, (self.t, self.x.copy()))
        g = [e(self.t, self.x) for e in evs]
        try:
            while solver.status == "running":
                t_old = solver.t
                self._step(solver)
                dense = solver.dense_output()
                g_new = [e(solver.t, solver.y) for e in evs]
                hit = self._first_root(evs, g, g_new, t_old, solver.t, dense)
                g = g_new
                if self._breaks and self._breaks[0] <= solver.t and (hit is None or self._breaks[0] < hit[0]):
                    hit = (self._breaks[0], -1)
                if hit is not None:
                    exact = (solver.t, solver.y.copy()) if hit[1] < 0 else None  # a time event
                    self._emit(hit[0], dense, exact)
                    return hit[0], hit[1], dense, exact
                self._emit(solver.t, dense, (solver.t, solver.y.copy()))
                yield
            self.t, self.x = float(solver.t), np.asarray(solver.y, dtype=float).copy()
            return None
        finally:
            self.nfev += solver.nfev
            self.h = solver.step_size if solver.step_size else self.h

    def _time_event(self, tb: float, dense: Any, exact: tuple[float, np.ndarray]) -> None:
        """A change's onset or a ramp's end: the state there, and the changes of the new segment."""
        self.x = exact[1] if tb == exact[0] else np.asarray(dense(tb), dtype=float).copy()
        before = self._ctx(tb)
        self.t = self._t_seg = tb
        self._breaks.pop(0)
        freeze_armature(self.x, tb, before, self._ctx(tb))

    def _step(self, solver: Any) -> None:
        solver.step()
        if solver.status == "failed":
            raise ModelError(f"the integrator failed at t = {solver.t:.4g} s: {solver.message}")
        if self.deadline is not None and time.monotonic() > self.deadline:
            raise ModelError(
                f"the run exceeded its wall-time budget of {self.ctx.sc.solver.max_wall_time:g} s "
                f"at t = {solver.t:.4g} s"
            )

    @staticmethod
    def _first_root(
        evs: list[Any], g: list[float], g_new: list[float], t_old: float, t_new: float, dense: Any
    ) -> tuple[float, int] | None:
        roots = []
        for j, e in enumerate(evs):
            if not _crossed(g[j], g_new[j], e.direction):
                continue
            if g[j] == 0.0:
                roots.append((t_old, e.row))
            else:
                tr = brentq(lambda tt, _e=e: _e(tt, dense(tt)), t_old, t_new, xtol=EVENT_TOL)
                roots.append((tr, e.row))
        return min(roots) if roots else None

    def _terminal_event(self, te: float, ev: int, dense: Any) -> None:
        """Reset the state at event ``ev`` (model.hybrid.EVENTS), switch the mode, log the event."""
        e = EVENTS[ev]
        xe = np.asarray(dense(te), dtype=float).copy()
        self.stalls = self.stalls + 1 if te - self.t < STALL_TIME else 0
        if not math.isnan(e.impact):  # an inelastic impact
            xe[1] = e.impact * self.ctx.stroke
            xe[2] = 0.0
        if e.halt:  # the piston stops where it is (it sticks, or turns)
            xe[2] = 0.0
        self._events.append({"t": te, "event": e.name})
        self.mode = e.to if e.to != REST else initial_mode(xe, self._ctx(te))
        enter(self.mode, xe, self._ctx(te))
        self.t, self.x = te, xe
        if self._breaks and self._breaks[0] == te:  # a change's time event at the same instant
            self._t_seg = self._breaks.pop(0)


_COMPILED_STATUS = {
    compiled.ST_FAILED: "the step size fell below the resolution of t",
    compiled.ST_MAXSTEPS: "too many steps",
}


class _Compiled:
    """:class:`model.compiled.CompiledRun` with its statuses raised as :class:`ModelError`."""

    def __init__(
        self, ctx: Context, x0: np.ndarray, mode0: int, t_eval: np.ndarray, t0: float, h: float | None
    ):
        self.run = compiled.CompiledRun(ctx, x0, mode0, t_eval, _atol(ctx), t0=t0)
        if h is not None and h > 0:
            self.run.S[compiled.S_H] = h

    @property
    def done(self) -> bool:
        return self.run.done

    def advance(self, max_samples: int) -> tuple[np.ndarray, np.ndarray]:
        t, X = self.run.advance(max_samples)
        status = self.run.status
        if status == compiled.ST_CHATTER:
            raise ModelError(_CHATTER)
        if status in _COMPILED_STATUS:
            t_now = float(self.run.S[compiled.S_T])
            raise ModelError(f"the integrator failed at t = {t_now:.4g} s: {_COMPILED_STATUS[status]}")
        return t, X

    def events(self) -> list[dict[str, Any]]:
        return self.run.events()

    def stats(self) -> dict[str, int]:
        return self.run.stats()

    @property
    def x(self) -> np.ndarray:
        return self.run.x

    @property
    def mode(self) -> int:
        return int(self.run.J[compiled.J_MODE])

    @property
    def h(self) -> float:
        return float(self.run.S[compiled.S_H])


def _run(
    ctx: Context,
    x0: np.ndarray,
    mode0: int,
    t_eval: np.ndarray,
    t0: float = 0.0,
    *,
    method: str | None = None,
    h: float | None = None,
    deadline: float | None = None,
) -> ScipyRun | _Compiled:
    """The run of the path that ``method`` (default: the scenario's) names."""
    method = ctx.sc.solver.method if method is None else method
    if method == COMPILED_METHOD:
        return _Compiled(ctx, x0, mode0, t_eval, t0, h)
    return ScipyRun(ctx, x0, mode0, t_eval, t0, method=method, h=h, deadline=deadline)


def _iterate(
    ctx: Context,
    t_eval: np.ndarray,
    events: list[dict[str, Any]],
    stats: dict[str, Any],
    chunk: int,
    method: str,
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Either path from the initial state: chunks of samples (stroke clipped to the stops)."""
    sv = ctx.sc.solver
    deadline = None if sv.max_wall_time is None else time.monotonic() + sv.max_wall_time
    if deadline is not None:
        chunk = min(chunk, 2000)  # look at the clock now and then
    at0 = context_at(ctx, 0.0)
    x = initial_state(at0)
    # the compiled path takes its starting mode from the twin of the guards its events use
    mode0 = compiled.start_mode(ctx, x) if method == COMPILED_METHOD else initial_mode(x, at0)
    run = _run(ctx, x, mode0, t_eval, method=method, deadline=deadline)
    n_events = 0
    while not run.done:
        t, X = run.advance(chunk)
        new = run.events()
        events.extend(new[n_events:])
        n_events = len(new)
        if deadline is not None and time.monotonic() > deadline:
            t_now = float(t[-1]) if t.size else 0.0
            raise ModelError(
                f"the run exceeded its wall-time budget of {sv.max_wall_time:g} s at t = {t_now:.4g} s"
            )
        if t.size:
            X = X.copy()
            X[1].clip(0.0, ctx.stroke, out=X[1])  # np.clip, in place
            yield t, X
    stats.update(run.stats(), method=method)


def integrate_iter(
    ctx: Context, t_eval: np.ndarray, events: list[dict[str, Any]], stats: dict[str, Any]
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Integrate the hybrid system on the scipy path (:class:`ScipyRun`, the scenario's method),
    yielding ``(t, X)`` chunks of the output grid as the integrator passes them (X has shape
    (5, n)). End-stop contacts and releases are appended to ``events``, solver statistics to
    ``stats``. The samples do not depend on how they are chunked.
    """
    yield from _iterate(ctx, t_eval, events, stats, CHUNK_SAMPLES, ctx.sc.solver.method)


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
    yield from _iterate(ctx, t_eval, events, stats, chunk, COMPILED_METHOD)


def advance(
    ctx: Context,
    x: np.ndarray,
    mode: int,
    t0: float,
    t1: float,
    h: float | None = None,
    *,
    method: str = COMPILED_METHOD,
) -> tuple[np.ndarray, int, list[dict[str, Any]], float | None]:
    """Advance a hybrid state from ``t0`` to ``t1`` (live sessions, co-simulation).

    ``method``: ``"Rodas4"`` (default) the compiled path, or one of scipy's (the reference path,
    :class:`ScipyRun`); the hybrid logic is each path's one driver. Returns ``(x, mode, events,
    h)``: the state at t1 (stroke clipped to the stops), the segment mode there (``FREE``,
    ``LOW``, ``HIGH``), the end-stop events on the way and the step size to pass as ``h`` to the
    next call (so a run of short calls does not restart from tiny steps). Raises
    :class:`ModelError` as :func:`simulate` does.
    """
    run = _run(ctx, x, mode, np.array([t0, t1]), t0, method=method, h=h)
    while not run.done:
        run.advance(2)
    x_new = np.array(run.x, dtype=float)
    x_new[1] = min(max(x_new[1], 0.0), ctx.stroke)
    if not np.all(np.isfinite(x_new)):
        raise ModelError("the run produced non-finite values; check the parameters and tolerances")
    return x_new, run.mode, run.events(), run.h


def warm_up() -> None:
    """Run a short simulation so that the compiled code is loaded (or compiled and cached).

    The compiled functions are cached on disk (numba ``cache=True``): a process that finds the
    cache loads them in a fraction of a second, one that does not compiles them (20-25 s).
    A server calls this at start-up so that its first request does not pay either.
    """
    from .metrics import warm_up as metrics_warm_up

    p = ServoParams()
    # the twins the reference path uses too once they are here (the tables' static pressure and
    # feed-forward, the metrics' scans): until then it runs their Python forms, so it never
    # waits for a compile
    compiled.static_pressure(float(gap(0.0, p)), compiled.pack_params(p))
    compiled.feedforward_into(np.array([p.p1 * 0.9]), compiled.pack_params(p), np.empty(1))
    FeedForward(p, fast=True).at_target(1.0)  # compiled.feedforward_at, with the types it is given
    metrics_warm_up()
    simulate(p, Scenario(kind="angle_step", t_end=0.05))


def load_compiled() -> None:
    """:func:`warm_up`, once per process, for a worker about to run a batch on the compiled path.

    Until a process has them, the tables' static pressure and the metrics' scan run their Python
    forms (so that nothing on a server waits for a compile), at tens of milliseconds a case; a
    batch worker (a pool's process, a Dask worker) that never called :func:`warm_up` would run
    every case that way. The twins give the same numbers.
    """
    from .metrics import compiled_ready

    if not (_compiled_ready() and compiled_ready()):
        warm_up()


def series_of(t: np.ndarray, X: np.ndarray, ctx: Context) -> dict[str, np.ndarray]:
    """Every named series from the states, evaluated with the same functions as the ODE (and
    with the run's changes in effect at each sample)."""
    if ctx.schedule.rows:
        parts = [_series(t[k : k + 1], X[:, k : k + 1], context_at(ctx, float(t[k]))) for k in range(t.size)]
        return (
            {name: np.concatenate([s[name] for s in parts]) for name in parts[0]}
            if parts
            else _series(t, X, ctx)
        )
    return _series(t, X, ctx)


def _series(t: np.ndarray, X: np.ndarray, ctx: Context) -> dict[str, np.ndarray]:
    p = ctx.p
    p2, y, v = X[0], X[1], X[2]
    theta = ctx.theta(y)
    i_cmd, sp, _ = command(t, X, ctx)
    stuck = ctx.fault.motor_stuck > 0.5
    i_coil = X[4] if (p.tau_tm > 0 or stuck) else np.asarray(i_cmd, dtype=float)
    x1 = gap(i_coil, p)
    f = np.asarray(piston_load(theta, p, ctx.sc.target))  # the load in force (load_model)
    return {
        "p2": p2,
        "Q1": np.asarray(q_in(p2, p)),
        "Q2": np.asarray(q_out(p2, x1, p)),
        "gap": np.asarray(x1),
        "current": np.asarray(i_coil, dtype=float) * np.ones_like(t),
        "y": y,
        "v": v,
        "theta": theta,
        "F": f,
        "M": f * np.asarray(dy_dtheta(theta, p)),  # model.aero.load_torque of the load in force
        "setpoint": np.asarray(sp, dtype=float) * np.ones_like(t),
    }


def series_compiled(
    t: np.ndarray, X: np.ndarray, ctx: Context, *, full: bool = True
) -> dict[str, np.ndarray]:
    """:func:`series_of` by its compiled twin (the same series, tested against it). ``full=False``:
    only the series the metrics read (:data:`METRIC_READS`), the same numbers."""
    P, times, values = ctx.packed
    out = np.empty((8, t.size))
    compiled.series_into(
        compiled.sample_times(t), np.ascontiguousarray(X, dtype=float), P, np.empty_like(P),
        ctx.packed_schedule[0], ctx.theta_grid, ctx.y_grid, ctx.iff_table, times, values, np.empty(5), out,
        full,
    )  # fmt: skip
    q1, q2, x1, current, theta, f, m, sp = out
    if not full:
        return {"p2": X[0], "current": current, "y": X[1], "v": X[2], "theta": theta}
    return {
        "p2": X[0], "Q1": q1, "Q2": q2, "gap": x1, "current": current, "y": X[1], "v": X[2],
        "theta": theta, "F": f, "M": m, "setpoint": sp,
    }  # fmt: skip


METRIC_READS = ("p2", "current", "y", "v", "theta")  # what run_metrics reads, with the states p2, y, v


def _check_finite(X: np.ndarray) -> None:
    """Never NaN silently: a run whose states p2, y, v (the rows of ``X``, and the series of the
    same names) left the finite numbers is an error."""
    if not np.isfinite(X[:3]).all():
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
        self._compiled = self.scenario.solver.method == COMPILED_METHOD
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
            _check_finite(X)
            series = with_derived(series_fn(t, X, self.ctx), self.params)
            self._t.append(t)
            self._x.append(X)
            yield {"t": t, **series}

    def result(self, *, series: bool = True) -> SimResult:
        """The whole run (integrating whatever has not been consumed yet), with metrics.

        ``series=False`` is for a study that keeps only the metrics: on the compiled path the
        result's series are only those the metrics read (:data:`METRIC_READS`); the metrics are
        the same numbers.
        """
        if not self._started:
            # nobody streams: one chunk (the samples are the same, see integrate_iter_compiled)
            self._started = True
            self._iter = self._raw(max(len(self.t_eval), 1))
        for t, X in self._iter:
            self._t.append(t)
            self._x.append(X)
        t = np.concatenate(self._t) if len(self._t) != 1 else self._t[0]
        X = np.concatenate(self._x, axis=1) if len(self._x) != 1 else self._x[0]
        _check_finite(X)
        if self._compiled and not series:
            out = series_compiled(t, X, self.ctx, full=False)
        elif self._compiled:
            out = with_derived(series_compiled(t, X, self.ctx), self.params)
        else:
            out = with_derived(series_of(t, X, self.ctx), self.params)
        metrics = run_metrics(t, out, self.ctx)
        return SimResult(
            t=t,
            series=out,
            metrics=metrics,
            params=self.params,
            scenario=self.scenario,
            events=self.events,
            stats=self.stats,
        )


def run_metrics(t: FloatArray, series: dict[str, FloatArray], ctx: Context) -> dict[str, StepMetrics]:
    """The step metrics of p2, y and theta, judged with what the run knows (model.metrics.judge):
    the current ``saturated`` at 0 or i_max over the last 10 % of the run, and, for the kinds with
    a target inside the travel, the plate ending ``on_stop`` (for y and theta; p2 settles on its
    own)."""
    sc, p = ctx.sc, ctx.p
    # the last 10 % of the run (t increases: the samples from the first at or past its start)
    i = series["current"][int(np.searchsorted(t, t[-1] - 0.1 * (t[-1] - t[0]), side="left")) :]
    tol = 1e-9 * p.i_max
    saturated = bool(i.max() <= tol or i.min() >= p.i_max - tol)
    y_end = float(series["y"][-1])
    on_stop = (
        sc.law.has_target
        and 0.0 < sc.target < p.theta_max
        and (y_end <= 1e-12 or y_end >= ctx.stroke * (1.0 - 1e-9))
    )
    out = {}
    for k in METRIC_SERIES:
        m = step_metrics(t, series[k], t_step=sc.t_step)
        out[k] = judge(m, saturated=saturated, on_stop=on_stop and k != "p2")
    return out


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
    series: bool = True,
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
    series : bool
        ``False`` for a study that keeps only the metrics: the result holds only the series the
        metrics read (:data:`METRIC_READS`, on the compiled path), at less cost.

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
    return Simulation(params, scenario, n_points=n_points, dt=dt, t_eval=t_eval).result(series=series)
