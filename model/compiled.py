"""The compiled path: the servo valve's right-hand side and a stiff integrator in numba.

Why a second form of the physics exists
---------------------------------------
The component functions (:mod:`model.flow`, :mod:`model.actuator`, ...) take a pydantic
:class:`~model.params.ServoParams` and numpy arrays of any shape (``np.where`` over both branches,
``np.asarray``); numba compiles neither. The functions below are their scalar twins over a flat
parameter vector ``P`` (indices ``I_*``), one twin per component function, named after it and
tested against it function by function (``tests/test_fast_accuracy.py``). Change the physics in
its module first, then here; the tests fail until both agree.

The hybrid driver
-----------------
:func:`integrate_chunk` steps the integrator of :mod:`model.rodas4` (RODAS4, the method alone)
over :func:`rhs_into`, with its analytic Jacobian :func:`jacobian_into` (checked against central
differences, ``tests/test_jacobian.py``), and keeps the hybrid logic of :mod:`model.system`: off
the stops the full Eq. 9 and a terminal event at y = 0 or y = stroke (inelastic impact), on a
stop the mechanics frozen until the net force exceeds the static friction; events are located on
the step's dense output to :data:`model.hybrid.EVENT_TOL`. A run can stop after a number of output
samples and resume from its saved state exactly as if it had not stopped, so chunked streams equal
whole runs. The segments, the events and the samples are here and nowhere else on this path.

The parameter vector
--------------------
``P`` is one flat float array; its layout is the table below (:class:`SlotTable`): each line
declares a slot, returns its index (the ``I_*`` names, plain integers that numba folds into the
code) and says where the value comes from, a ServoParams field, a value derived from those by
:func:`derive_into`, a value of the scenario alone (computed once per scenario, which a study's
cases share), or a value of the run's context. :func:`pack_params` and
:func:`pack` fill ``P`` from the same table, and the import fails, naming the field, if
ServoParams has a field that is neither packed nor listed in ``_NOT_PACKED`` with the reason.

A gain schedule (:class:`model.scenario.Controller`, gains linear in the setpoint) costs a run
nothing where the setpoint is the target all run (``angle_step``): :func:`pack` writes the
schedule's gains at the target into the gain slots. Where the setpoint moves (a setpoint
profile) :func:`pack` appends the schedule after the ``N_P`` slots, its setpoints, kp, ki and kd
(``P[I_NSCHED]`` rows each), and :func:`command_at` reads the gains there
(:func:`scheduled_gains`); ``P[I_NSCHED] = 0`` otherwise, and the gain slots are read as before.

Everything is cached on disk (:func:`model._jit.jit`, ``njit(cache=True)`` with the cache keyed on
all the compiled path's sources, see :mod:`model._jit`): the first import after a change
compiles (tens of seconds), later processes load the machine code.

Speed. Everything runs without numba's reference counting (``_nrt=False``, see :mod:`model._jit`):
the compiled path allocates nothing, its callers (:class:`CompiledRun`,
:func:`model.system.series_compiled`) pass every array it works in. With reference counting each
array handed to a helper took an atomic increment and decrement that LLVM cannot remove around
branches, and those barriers were a third of a run; without it a helper costs nothing, so the
integrator and the driver can be split into functions. The small functions are ``inline="always"``
(numba copies them into their callers) and ``rhs_into`` is ``forceinline`` (LLVM inlines it into
the integrator's three places: the value, the time derivative and the stage loop; the Jacobian is
analytic and evaluates no right-hand side); the stages are one loop over the coefficient tables so
that the right-hand side appears once there. What runs rarely (an event's location and reset, a new
segment, a change's time event, the changes applied to P) is a plain compiled call instead, which
without reference counts costs next to nothing and keeps the first compilation short (about 20 s
here; every inlined copy is compiled again). ``series_into`` and ``static_pressure`` stay plain
entry points. Inlining ``rhs_into`` at the numba level instead, into six unrolled stages, compiled
seven times longer for the same speed."""

from __future__ import annotations

import functools
import math
import operator
from collections.abc import Callable
from typing import Any

import numpy as np
from pydantic import BaseModel

from ._jit import jit
from .aero import RAD2DEG
from .faults import HEALTHY
from .flow import P_FLOOR, PR_LAMINAR
from .hybrid import (
    EV_COEF,
    EV_DIR,
    EV_HALT,
    EV_IMPACT,
    EV_MODE,
    EV_STICKING,
    EV_TO,
    EVENT_NAMES,
    EVENT_TOL,
    FREE,
    HIGH,  # noqa: F401 (the mode numbers, re-exported)
    LOW,  # noqa: F401
    MAX_SEGMENTS,
    MAX_STALLS,
    MODE_KICK,
    MODE_MOVES,
    MODE_REST,
    MODE_STICKING,
    REST,
    STALL_TIME,
    STICK_BAND,
)
from .kinds import (
    LAW_ACTUATOR_TEST,
    LAW_ANGLE_STEP,
    LAW_CURRENT_STEP,
    LAW_FEEDFORWARD_STEP,
    LAW_PROFILE_CURRENT,
    SHAPE_RAMP,
    SHAPE_SINE,
    SHAPES,
)
from .linkage import ROOT_FLOOR
from .params import CHAMBERS, ServoParams
from .rodas4 import (
    J_NFEV,
    J_NREJ,
    J_NSTEP,
    S_H,
    STEP_OK,
    STEP_TOO_SMALL,
    XI,
    XN,
    dense,
    restart,
    workspace,
)
from .rodas4 import N_J as N_J_RODAS
from .rodas4 import N_S as N_S_RODAS
from .rodas4 import step as rodas_step


# --- the parameter vector P: one table -----------------------------------------------------------
class SlotTable:
    """The layout of ``P``: each slot's index, and where its value comes from.

    Built one slot at a time below; each call returns the slot's index, so the ``I_*`` names the
    compiled functions read (plain integers: numba folds them into the code) and the packing of
    :func:`pack_params` and :func:`pack` come from the same lines. Sources: a
    :class:`~model.params.ServoParams` field (``field``), a value computed from those slots by the
    compiled :func:`derive_into` (``derived``), a value of the scenario alone (``scenario``), or a
    value of the run's :class:`~model.system.Context` (``run``).
    """

    def __init__(self) -> None:
        self.names: list[str] = []
        self.fields: dict[str, tuple[int, Callable[[Any], float]]] = {}
        self.derived_slots: list[int] = []
        self.run_slots: list[tuple[int, Callable[[Any], float]]] = []
        self.scenario_slots: list[tuple[int, Callable[[Any], float]]] = []

    def _new(self, name: str) -> int:
        if name in self.names:
            raise RuntimeError(f"model.compiled: slot {name!r} is declared twice")
        self.names.append(name)
        return len(self.names) - 1

    def field(self, name: str, convert: Callable[[Any], float] = float) -> int:
        """A ServoParams field, ``convert``-ed to a float (a choice to a flag, None to NaN)."""
        i = self._new(name)
        self.fields[name] = (i, convert)
        return i

    def derived(self, name: str) -> int:
        """A value :func:`derive_into` computes from the field slots."""
        i = self._new(name)
        self.derived_slots.append(i)
        return i

    def run(self, name: str, source: Callable[[Any], float]) -> int:
        """A value of the run: ``source(ctx)`` of its :class:`~model.system.Context`."""
        i = self._new(name)
        self.run_slots.append((i, source))
        return i

    def scenario(self, name: str, source: Callable[[Any], float]) -> int:
        """A value of the scenario alone: ``source(sc)`` of its :class:`~model.scenario.Scenario`
        (the same for every case of a study, so :func:`pack` computes these once per scenario)."""
        i = self._new(name)
        self.scenario_slots.append((i, source))
        return i

    def close(self, model: type[BaseModel], not_packed: dict[str, str]) -> int:
        """Check that every field of ``model`` has a slot or a reason not to; the size of P."""
        fields = set(model.model_fields)
        missing = sorted(fields - set(self.fields) - set(not_packed))
        stale = sorted((set(self.fields) | set(not_packed)) - fields)
        if missing or stale:
            raise RuntimeError(
                "model.compiled's parameter vector is out of step with ServoParams: "
                + (
                    f"no slot for {', '.join(missing)} (add `I_X = _T.field(name)` to the table in "
                    "model/compiled.py, or list it in _NOT_PACKED with the reason the compiled "
                    "path does not need it); "
                    if missing
                    else ""
                )
                + (f"{', '.join(stale)} packed or listed but not a field" if stale else "")
            )
        return len(self.names)


# the values of P[I_CHAMBER]: the compiled path's own numbering of model.params.CHAMBERS
CHAMBER_ISOTHERMAL, CHAMBER_POLYTROPIC, CHAMBER_ADIABATIC = 0.0, 1.0, 2.0
# the values of P[I_FRICTION]: the Stribeck sliding law from 1 on, the sticking modes from 2 on
FRICTION_SMOOTH, FRICTION_STRIBECK, FRICTION_STICK_SLIP = 0.0, 1.0, 2.0
_FRICTION_NUMBER = {
    "smooth": FRICTION_SMOOTH,
    "stribeck": FRICTION_STRIBECK,
    "stick_slip": FRICTION_STICK_SLIP,
}
_CHAMBER_NUMBER = {
    "isothermal": CHAMBER_ISOTHERMAL,
    "polytropic": CHAMBER_POLYTROPIC,
    "adiabatic": CHAMBER_ADIABATIC,
}


def _flag(value: str) -> Callable[[Any], float]:
    return lambda v: float(v == value)


def _nan_if_none(v: Any) -> float:
    return math.nan if v is None else float(v)


def _profile(name: str) -> Callable[[Any], float]:
    return lambda sc: 0.0 if sc.profile is None else float(getattr(sc.profile, name))


_T = SlotTable()
# ServoParams fields
I_P1 = _T.field("p1")
I_P0 = _T.field("p0")
I_T2 = _T.field("T2")
I_T0 = _T.field("T0", _nan_if_none)
I_C1 = _T.field("C1")
I_K = _T.field("k")
I_R = _T.field("R")
I_D1 = _T.field("d1")
I_D2 = _T.field("d2")
I_LC0 = _T.field("lc0")
I_BORE = _T.field("nozzle_area", _flag("bore_limited"))
I_TMA = _T.field("tm_a0")
I_TMB = _T.field("tm_b0")
I_TMC = _T.field("tm_c0")
I_TAUTM = _T.field("tau_tm")
I_IMAX = _T.field("i_max")
I_V = _T.field("V")
I_CHAMBER = _T.field("chamber", lambda v: _CHAMBER_NUMBER[v])  # model.params.CHAMBERS
I_NPOLY = _T.field("n_poly")
I_A1 = _T.field("A1")
I_A01 = _T.field("A01")
I_MY = _T.field("my")
I_KY = _T.field("ky")
I_PRELOAD = _T.field("preload")
I_BY = _T.field("By")
I_FRICTION = _T.field("friction", lambda v: _FRICTION_NUMBER[v])  # smooth 0, stribeck 1, stick_slip 2
I_FC = _T.field("Fc")
I_FS = _T.field("Fs")
I_VST = _T.field("v_stribeck")
I_VSM = _T.field("v_smooth")
I_L1 = _T.field("l1")
I_L2 = _T.field("l2")
I_B0 = _T.field("b0")
I_G0 = _T.field("g0")
I_LA1 = _T.field("a1")
I_LB1 = _T.field("b1")
I_LC1 = _T.field("c1")
I_LA2 = _T.field("a2")
I_LB2 = _T.field("b2")
I_LC2 = _T.field("c2")
I_LA3 = _T.field("a3")
I_LB3 = _T.field("b3")
I_LC3 = _T.field("c3")
I_LSCALE = _T.field("load_scale")
I_HELD = _T.field("load_model", _flag("held_at_target"))
# derived from the fields (derive_into)
I_TSUP = _T.derived("T_supply")  # ServoParams.T_supply
I_RC = _T.derived("critical_ratio")  # of k
I_E = _T.derived("pin_offset")  # l2 sin(b0) - l1 sin(g0), the linkage's lateral offset
I_KINV = _T.derived("1/k")
I_P1K = _T.derived("p1^(1/k)")
I_P0K = _T.derived("p0^(1/k)")
I_FSTATIC = _T.derived("static_friction")  # model.actuator.static_friction
I_FTARGET = _T.derived("load_at_target")  # load_force(target): the held load (piston_load)
# the scenario and its context
I_LAW = _T.scenario("law", lambda sc: float(sc.law.number))  # model.kinds.LAWS
I_CLOSED = _T.scenario("law.closed_loop", lambda sc: float(sc.law.closed_loop))
I_TIMEDEP = _T.scenario("law.time_dependent", lambda sc: float(sc.law.time_dependent))
I_HAS_TARGET = _T.scenario("law.has_target", lambda sc: float(sc.law.has_target))
I_TARGET = _T.scenario("target", lambda sc: float(sc.target))
I_CURRENT = _T.scenario("current", lambda sc: _nan_if_none(sc.current))
I_I0 = _T.scenario("initial_current", lambda sc: float(sc.initial_current))
I_TSTEP = _T.scenario("t_step", lambda sc: float(sc.t_step))
I_KP = _T.scenario("controller.kp", lambda sc: _gain_slot(sc, 0))
I_KI = _T.scenario("controller.ki", lambda sc: _gain_slot(sc, 1))
I_KD = _T.scenario("controller.kd", lambda sc: _gain_slot(sc, 2))
I_NSCHED = _T.scenario("controller.schedule rows", lambda sc: float(_tail_rows(sc)))  # P's tail (pack)
I_FF = _T.scenario("controller.feedforward", lambda sc: float(sc.controller.feedforward))
I_IFF = _T.run("i_ff_target", lambda ctx: float(ctx.i_ff_target))  # feed-forward of the target
I_FFC = _T.run("ff_of_target", lambda ctx: _ff_of_target(ctx))
I_STROKE = _T.run("stroke", lambda ctx: float(ctx.stroke))
I_PROF_SHAPE = _T.scenario("profile.shape", lambda sc: _shape_number(sc.profile))
I_PROF_START = _T.scenario("profile.start", _profile("start"))
I_PROF_END = _T.scenario("profile.end", _profile("end"))
I_PROF_T0 = _T.scenario("profile.t0", _profile("t0"))
I_PROF_DUR = _T.scenario("profile.duration", _profile("duration"))
I_PROF_OFF = _T.scenario("profile.offset", _profile("offset"))
I_PROF_AMP = _T.scenario("profile.amplitude", _profile("amplitude"))
I_PROF_FREQ = _T.scenario("profile.frequency", _profile("frequency"))
# the faults' plant inputs (model.faults.HEALTHY): healthy at the start, moved by a fault's rows
I_LEAK = _T.run("leak_d", lambda ctx: float(ctx.fault.leak_d))
I_SBIAS = _T.run("sensor_bias", lambda ctx: float(ctx.fault.sensor_bias))
I_STUCK = _T.run("motor_stuck", lambda ctx: float(ctx.fault.motor_stuck))
# fields the compiled path does not read, and why
_NOT_PACKED = {
    "stroke": "the stroke comes from the run's context (ctx.stroke = ServoParams.stroke_eff)",
}
N_P = _T.close(ServoParams, _NOT_PACKED)
if set(_CHAMBER_NUMBER) != set(CHAMBERS):
    raise RuntimeError("model.compiled._CHAMBER_NUMBER must number every chamber of model.params.CHAMBERS")


# --- component twins (each mirrors the function of the same name in its module) ------------------
@jit(inline="always")
def critical_ratio(k):
    """Twin of :func:`model.flow.critical_ratio`."""
    return (2.0 / (k + 1.0)) ** (k / (k - 1.0))


@jit(inline="always")
def _psi_of(r, a, k):
    # r^(2/k) - r^((k+1)/k) = a^2 - r a with a = r^(1/k): one power, or none if a is known
    return math.sqrt(max(2.0 * k / (k - 1.0) * (a * a - r * a), 0.0))


@jit(inline="always")
def _psi_raw(r, k):
    return _psi_of(r, r ** (1.0 / k), k)


@jit(inline="always")
def flow_function(r, k, rc=-1.0, a=-1.0):
    """Twin of :func:`model.flow.flow_function` (scalar); ``rc`` the critical ratio and ``a``
    r^(1/k), if the caller knows them. The value of :func:`flow_function_slope` (compiled
    inline: the unused slope compiles away, all but about 1 % of a run, docs/performance.md)."""
    return flow_function_slope(r, k, rc, a)[0]


@jit(inline="always")
def orifice_flow(area, cd, pa, ta, pb, tb, k, R, rc=-1.0, apa=-1.0, apb=-1.0):
    """Twin of :func:`model.flow.orifice_flow` (scalar); ``apa``, ``apb`` = pa^(1/k), pb^(1/k)
    if the caller knows them: (pd/pu)^(1/k) is then a division, not a power. The value of
    :func:`orifice_flow_slope`."""
    return orifice_flow_slope(area, area, cd, pa, ta, pb, tb, k, R, rc, apa, apb)[0]


@jit(inline="always")
def root_k(p2, P):
    """p2^(1/k), which both orifices' pressure ratios share (-1: not defined, p2 <= 0)."""
    return p2 ** P[I_KINV] if p2 > 0.0 else -1.0


@jit(inline="always")
def q_in(p2, P, b=-1.0):
    """Twin of :func:`model.flow.q_in`; ``b`` = :func:`root_k` of p2 if known."""
    area = math.pi * P[I_D1] ** 2 / 4.0
    return orifice_flow(
        area, P[I_C1], P[I_P1], P[I_TSUP], p2, P[I_T2], P[I_K], P[I_R], P[I_RC], P[I_P1K], b
    )  # fmt: skip


@jit(inline="always")
def area_curtain(x1, P):
    """Twin of :func:`model.flow.area_curtain`: the curtain, or curtain and bore in series."""
    ac = math.pi * P[I_D2] * max(x1, 0.0)
    if P[I_BORE] < 0.5:
        return ac
    ab = math.pi * P[I_D2] ** 2 / 4.0
    return ac * ab / math.sqrt(ac * ac + ab * ab)


@jit(inline="always")
def q_out(p2, x1, P, b=-1.0):
    """Twin of :func:`model.flow.q_out` (with :func:`model.flow.area_curtain`); ``b`` as in q_in."""
    area = area_curtain(x1, P)
    return orifice_flow(
        area, P[I_C1], p2, P[I_T2], P[I_P0], P[I_T2], P[I_K], P[I_R], P[I_RC], b, P[I_P0K]
    )  # fmt: skip


@jit(inline="always")
def q_leak(p2, P, b=-1.0):
    """Twin of :func:`model.flow.q_leak` at the leak diameter P[I_LEAK]; ``b`` as in q_in."""
    area = math.pi * P[I_LEAK] ** 2 / 4.0
    return orifice_flow(
        area, P[I_C1], p2, P[I_T2], P[I_P0], P[I_T2], P[I_K], P[I_R], P[I_RC], b, P[I_P0K]
    )  # fmt: skip


@jit()
def static_pressure(x1, P, iterations=80):
    """Twin of :func:`model.flow.static_pressure` (scalar bisection, same iterations)."""
    lo, hi = P[I_P0], P[I_P1]
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        b = root_k(mid, P)
        if q_in(mid, P, b) - q_out(mid, x1, P, b) > 0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


@jit(inline="always")
def gap_for_pressure(p2, P):
    """Twin of :func:`model.flow.gap_for_pressure` (scalar; NaN outside the valve's range)."""
    if not (P[I_P0] < p2 < P[I_P1]):
        return math.nan
    b = root_k(p2, P)
    # Q2 per metre of the uncapped curtain, and the gap of the curtain law
    unit = orifice_flow(
        math.pi * P[I_D2] * 1e-6, P[I_C1], p2, P[I_T2], P[I_P0], P[I_T2], P[I_K], P[I_R], P[I_RC], b, P[I_P0K]
    ) / 1e-6  # fmt: skip
    x1 = q_in(p2, P, b) / unit if unit != 0.0 else math.nan
    if P[I_BORE] > 0.5:  # model.flow.gap_for_area, closed form
        a = math.pi * P[I_D2] * x1
        ab = math.pi * P[I_D2] ** 2 / 4.0
        x1 = a * ab / math.sqrt(ab * ab - a * a) / (math.pi * P[I_D2]) if a < ab else math.nan
    return x1 if math.isfinite(x1) else math.nan


@jit(inline="always")
def current_for_gap(x1, P):
    """Twin of :func:`model.torque_motor.current_for_gap` (the rising branch; NaN out of 0..i_max)."""
    a, b, c = P[I_TMA], P[I_TMB], P[I_TMC] - (P[I_LC0] - x1)
    if abs(a) < 1e-300:
        i = -c / b
    else:
        disc = b * b - 4.0 * a * c
        i = (-b + math.sqrt(disc)) / (2.0 * a) if disc >= 0.0 else math.nan
    if i >= -1e-12 and i <= P[I_IMAX] + 1e-12:
        return min(max(i, 0.0), P[I_IMAX])
    return math.nan


@jit()
def feedforward_into(ph, P, out):
    """``out[j]`` = the current (A) whose static gap holds the pressure ``ph[j]``: twin of
    ``current_for_gap(gap_for_pressure(ph))`` (NaN out of reach), element by element."""
    for j in range(ph.shape[0]):
        out[j] = current_for_gap(gap_for_pressure(ph[j], P), P)


@jit(inline="always")
def np_interp2(x, x0, x1, f0, f1):
    """``np.interp(x, [x0, x1], [f0, f1])`` for x0 < x1, to the bit: numpy's own formula (the
    slope, then ``slope * (x - x0) + f0``) and its special cases (the ends held, a node's value
    exact, a NaN retried from the right node). :func:`interp`, the right-hand side's, rounds
    otherwise; this one serves values that numpy computes on the reference path."""
    if x < x0:
        return f0
    if x >= x1:
        return f1
    if x == x0:
        return f0
    slope = (f1 - f0) / (x1 - x0)
    r = slope * (x - x0) + f0
    if math.isnan(r):
        r = slope * (x - x1) + f1
        if math.isnan(r) and f0 == f1:
            r = f0
    return r


@jit()
def feedforward_at(target, tg, ph, ph_target, P, grid, out):
    """Twin of :meth:`model.system.FeedForward.at_target`, in one call: ``out[0]`` the clipped
    feed-forward table's value at ``target`` (``np.interp`` over the two table points around it),
    ``out[1]`` the exact current that holds ``ph_target`` (NaN out of reach). ``grid``: the table
    if it is built (its two points are read), else any array of another length (the two points
    are computed from ``ph``, as the table computes them). A point out of the valve's reach is
    clipped as :func:`model.system._clipped` clips it: to 0 at or below p2 at 0 mA (computed only
    then, as :func:`model.system._p_lo` computes it), to i_max above."""
    n = tg.shape[0]
    j = 0  # np.searchsorted(tg, target, side="right") - 1, within 0 .. n - 2
    if target >= tg[n - 1]:
        j = n - 2
    elif target >= tg[0]:
        j = min(bracket(target, tg), n - 2)
    if grid.shape[0] == n:
        f0, f1 = grid[j], grid[j + 1]
    else:
        f0 = current_for_gap(gap_for_pressure(ph[j], P), P)
        f1 = current_for_gap(gap_for_pressure(ph[j + 1], P), P)
        if math.isnan(f0) or math.isnan(f1):
            p_lo = static_pressure(gap(0.0, P), P)
            if math.isnan(f0):
                f0 = 0.0 if ph[j] <= p_lo else P[I_IMAX]
            if math.isnan(f1):
                f1 = 0.0 if ph[j + 1] <= p_lo else P[I_IMAX]
    out[0] = np_interp2(target, tg[j], tg[j + 1], f0, f1)
    out[1] = current_for_gap(gap_for_pressure(ph_target, P), P)


@jit(inline="always")
def gap(i, P):
    """Twin of :func:`model.torque_motor.gap`."""
    return max(P[I_LC0] - (P[I_TMA] * i**2 + P[I_TMB] * i + P[I_TMC]), 0.0)


@jit(inline="always")
def load_force(theta, P):
    """Twin of :func:`model.aero.load_force`."""
    td = theta * RAD2DEG
    f = (
        P[I_LA1] * math.sin(P[I_LB1] * td + P[I_LC1])
        + P[I_LA2] * math.sin(P[I_LB2] * td + P[I_LC2])
        + P[I_LA3] * math.sin(P[I_LB3] * td + P[I_LC3])
    )
    return P[I_LSCALE] * f


@jit(inline="always")
def piston_load(theta, P):
    """Twin of :func:`model.aero.piston_load` (the target's force is P[I_FTARGET], derive_into)."""
    if P[I_HELD] > 0.5:
        return P[I_FTARGET]
    return load_force(theta, P)


@jit(inline="always")
def dy_dtheta(theta, P):
    """Twin of :func:`model.linkage.dy_dtheta`: the value of :func:`dy_dtheta_slope`."""
    return dy_dtheta_slope(theta, P)[0]


@jit(inline="always")
def spring_force(y, P):
    """Twin of :func:`model.actuator.spring_force`."""
    return P[I_KY] * y + P[I_PRELOAD]


@jit(inline="always")
def drive_force(p2, y, theta, P):
    """Twin of :func:`model.actuator.drive_force`."""
    return (p2 * P[I_A1] - P[I_P0] * P[I_A01]) - spring_force(y, P) - piston_load(theta, P)


@jit(inline="always")
def friction_force(v, P):
    """Twin of :func:`model.actuator.friction_force`: the value of :func:`friction_slope`."""
    return friction_slope(v, P)[0]


@jit(inline="always")
def acceleration(p2, y, v, theta, P):
    """Twin of :func:`model.actuator.acceleration`."""
    return (drive_force(p2, y, theta, P) - P[I_BY] * v - friction_force(v, P)) / P[I_MY]


@jit(inline="always")
def profile_value(t, P, times, values):
    """Twin of :func:`model.system._profile_value` (scalar)."""
    shape = int(P[I_PROF_SHAPE])
    t0 = P[I_PROF_T0]
    if shape == SHAPE_RAMP:
        if P[I_PROF_DUR] <= 0:
            return P[I_PROF_END] if t >= t0 else P[I_PROF_START]
        s = min(max((t - t0) / P[I_PROF_DUR], 0.0), 1.0)
        return P[I_PROF_START] + (P[I_PROF_END] - P[I_PROF_START]) * s
    if shape == SHAPE_SINE:
        if t >= t0:
            return P[I_PROF_OFF] + P[I_PROF_AMP] * math.sin(2 * math.pi * P[I_PROF_FREQ] * (t - t0))
        return P[I_PROF_OFF]
    return interp(t, times, values)


@jit(inline="always")
def profile_rate(t, P, times, values):
    """Twin of :func:`model.system._profile_rate`: the profile's time derivative (scalar)."""
    shape = int(P[I_PROF_SHAPE])
    t0 = P[I_PROF_T0]
    if shape == SHAPE_RAMP:
        dur = P[I_PROF_DUR]
        if dur > 0 and t0 <= t < t0 + dur:
            return (P[I_PROF_END] - P[I_PROF_START]) / dur
        return 0.0
    if shape == SHAPE_SINE:
        if t >= t0:
            w = 2 * math.pi * P[I_PROF_FREQ]
            return P[I_PROF_AMP] * w * math.cos(w * (t - t0))
        return 0.0
    n = times.shape[0]
    if n < 2 or t < times[0] or t >= times[n - 1]:
        return 0.0
    lo = bracket(t, times)
    return (values[lo + 1] - values[lo]) / (times[lo + 1] - times[lo])


@jit(inline="always")
def bracket(x, xp):
    """The ``lo`` of the segment ``xp[lo] <= x < xp[lo + 1]`` of an increasing ``xp`` (binary
    search), for ``xp[0] <= x < xp[-1]``: the one search of :func:`interp` and the profile slope."""
    lo, hi = 0, xp.shape[0] - 1
    while hi - lo > 1:
        mid = (lo + hi) >> 1
        if xp[mid] <= x:
            lo = mid
        else:
            hi = mid
    return lo


@jit(inline="always")
def interp(x, xp, fp):
    """Twin of ``np.interp`` for a scalar x and increasing xp (binary search, ends held; its own
    rounding, see :func:`np_interp2`): the value of :func:`interp_slope`."""
    return interp_slope(x, xp, fp)[0]


@jit(inline="always")
def law_value(t, P, times, values):
    """Twin of the laws of :func:`model.system.command` (``model.system._LAWS``): the setpoint
    (NaN for none) and the current the law sets itself (NaN where the PID acts)."""
    law = int(P[I_LAW])
    before = t < P[I_TSTEP]
    if law == LAW_FEEDFORWARD_STEP:
        return P[I_TARGET], (P[I_I0] if before else P[I_IFF])
    if law == LAW_ANGLE_STEP:
        return P[I_TARGET], (P[I_I0] if before else math.nan)
    if law == LAW_CURRENT_STEP:
        return math.nan, (P[I_I0] if before else P[I_CURRENT])
    if law == LAW_PROFILE_CURRENT:
        return math.nan, profile_value(t, P, times, values)
    if law == LAW_ACTUATOR_TEST:
        return math.nan, 0.0  # p2 imposed (rhs_into): the current plays no part
    return profile_value(t, P, times, values), math.nan  # LAW_PROFILE_SETPOINT


@jit(inline="always")
def scheduled_gains(sp, P):
    """Twin of :meth:`model.scenario.Controller.gains` over the schedule in P's tail (:func:`pack`):
    (kp, ki, kd) linear in the setpoint between the rows, held at the end rows outside them."""
    n = int(P[I_NSCHED])
    o = P.shape[0] - 4 * n  # P's last 4 n values: the setpoints, then n values of kp, of ki, of kd
    if sp <= P[o]:
        return P[o + n], P[o + 2 * n], P[o + 3 * n]
    if sp >= P[o + n - 1]:
        return P[o + 2 * n - 1], P[o + 3 * n - 1], P[o + 4 * n - 1]
    lo = 0
    while P[o + lo + 1] <= sp:
        lo += 1
    s = (sp - P[o + lo]) / (P[o + lo + 1] - P[o + lo])
    a = o + n + lo
    kp = P[a] + (P[a + 1] - P[a]) * s
    a += n
    ki = P[a] + (P[a + 1] - P[a]) * s
    a += n
    kd = P[a] + (P[a + 1] - P[a]) * s
    return kp, ki, kd


@jit(inline="always")
def command_at(t, x, theta, P, th_grid, iff_grid, times, values):
    """Twin of :func:`model.system.command` at one time, given theta = ctx.theta(y):
    (current, setpoint, integrator rate). The values of :func:`command_slope` (the unused
    derivatives compile away)."""
    i, sp, dxi, _di_dy, _di_dv, _di_dxi, _dxi_dy = command_slope(
        t, x, theta, 0.0, P, th_grid, iff_grid, times, values
    )  # fmt: skip
    return i, sp, dxi


@jit(forceinline=True)
def rhs_into(t, x, mode, P, th_grid, y_grid, iff_grid, times, values, out):
    """Twin of :func:`model.system.rhs`, writing dx/dt into ``out``."""
    p2, y, v, ia = x[0], x[1], x[2], x[4]
    theta = interp(y, y_grid, th_grid)
    i_cmd, _sp, dxi = command_at(t, x, theta, P, th_grid, iff_grid, times, values)
    tau = P[I_TAUTM]
    stuck = P[I_STUCK] > 0.5
    i_coil = ia if (tau > 0 or stuck) else i_cmd
    x1 = gap(i_coil, P)
    b = root_k(p2, P)
    net = q_in(p2, P, b) - q_out(p2, x1, P, b)
    if P[I_LEAK] > 0.0:
        net -= q_leak(p2, P, b)
    chamber = P[I_CHAMBER]
    if int(P[I_LAW]) == LAW_ACTUATOR_TEST:
        dp2 = profile_rate(t, P, times, values)
    elif chamber == CHAMBER_ISOTHERMAL:
        dp2 = P[I_R] * P[I_T2] / P[I_V] * net
    elif chamber == CHAMBER_ADIABATIC:
        dp2 = P[I_K] * P[I_R] * P[I_T2] / P[I_V] * net
    else:
        vol = P[I_V] + P[I_A1] * y
        dp2 = P[I_NPOLY] * (P[I_R] * P[I_T2] * net - p2 * P[I_A1] * v) / vol
    out[0] = dp2
    if MODE_MOVES[mode]:
        out[1] = v
        out[2] = acceleration(p2, y, v, theta, P)
    else:
        out[1] = 0.0
        out[2] = 0.0
    out[3] = dxi
    out[4] = (i_cmd - ia) / tau if (tau > 0 and not stuck) else 0.0


# --- the Jacobian of rhs_into (analytic; each partial mirrors the twin it differentiates) ---------
# On the branch each twin takes (one-sided at its kinks: a clip, a max, a switch of flow regime,
# a node of an interpolation table), so that the integrator's matrix is that of the right-hand
# side it steps. jacobian_into also gives the right-hand side's value, to the bit rhs_into's (the
# same operations in the same order): a step needs both at its start, and they share the powers,
# roots and sines. tests/test_jacobian.py checks both against rhs_into.
@jit(inline="always")
def flow_function_slope(r, k, rc, a=-1.0):
    """The flow function psi(r) (:func:`flow_function`'s value, its one home) and its derivative
    in r: (psi, dpsi/dr); r is clipped to 0..1, where psi is flat outside (the clipped r, 0 or 1,
    takes the choked or the laminar branch)."""
    flat = r < 0.0 or r > 1.0
    r = min(max(r, 0.0), 1.0)
    if r > PR_LAMINAR:
        psi_l = _psi_raw(PR_LAMINAR, k)
        return psi_l * (1.0 - r) / (1.0 - PR_LAMINAR), 0.0 if flat else -psi_l / (1.0 - PR_LAMINAR)
    if rc < 0.0:
        rc = critical_ratio(k)
    if r <= rc:
        return _psi_raw(rc, k), 0.0  # choked
    if a < 0.0:
        a = r ** (1.0 / k)
    c = 2.0 * k / (k - 1.0)
    psi2 = c * (a * a - r * a)
    if psi2 <= 0.0:
        return math.sqrt(max(psi2, 0.0)), 0.0
    psi = math.sqrt(psi2)
    # d/dr (r^(2/k) - r^((k+1)/k)) = (2/k) a^2 / r - ((k+1)/k) a
    return psi, c * (2.0 / k * (a * a / r) - (k + 1.0) / k * a) / (2.0 * psi)


@jit(inline="always")
def orifice_flow_slope(area, area2, cd, pa, ta, pb, tb, k, R, rc=-1.0, apa=-1.0, apb=-1.0):
    """The orifice flow (:func:`orifice_flow`'s value, its one home) at ``area`` and at
    ``area2`` (two orifices between the same pressures) and the flow's derivatives per unit area:
    (Q, Q2, u, du/dpa, du/dpb), the flow being area * u."""
    if pa >= pb:
        pu, pd, tu, sgn, au, ad = pa, pb, ta, 1.0, apa, apb
    else:
        pu, pd, tu, sgn, au, ad = pb, pa, tb, -1.0, apb, apa
    pf = max(pu, P_FLOOR)
    r = pd / pf
    a = ad / au if (au > 0.0 and ad >= 0.0 and pu >= P_FLOOR) else -1.0
    psi, dpsi = flow_function_slope(r, k, rc, a)
    sr = math.sqrt(R * tu)
    q = sgn * (cd * area * pu / sr * psi)
    q2 = sgn * (cd * area2 * pu / sr * psi)
    c = sgn * cd / sr
    du_dpd = c * pu * dpsi / pf
    du_dpu = c * (psi - dpsi * r) if pu > P_FLOOR else c * psi  # r = pd / pu above the floor
    if pa >= pb:
        return q, q2, c * pu * psi, du_dpu, du_dpd
    return q, q2, c * pu * psi, du_dpd, du_dpu


@jit(inline="always")
def area_curtain_slope(x1, P):
    """d :func:`area_curtain` / d x1."""
    if x1 <= 0.0:
        return 0.0  # max(x1, 0): flat below
    dac = math.pi * P[I_D2]
    if P[I_BORE] < 0.5:
        return dac
    ac = dac * x1
    ab = math.pi * P[I_D2] ** 2 / 4.0
    s = math.sqrt(ac * ac + ab * ab)
    return dac * ab**3 / (s * s * s)  # d/dac (ac ab / s) = ab^3 / s^3


@jit(inline="always")
def gap_slope(i, P):
    """d :func:`gap` / d i."""
    if P[I_LC0] - (P[I_TMA] * i**2 + P[I_TMB] * i + P[I_TMC]) > 0.0:
        return -(2.0 * P[I_TMA] * i + P[I_TMB])
    return 0.0


@jit(inline="always")
def piston_load_slope(theta, P):
    """d :func:`piston_load` / d theta (0 for the held load)."""
    if P[I_HELD] > 0.5:
        return 0.0
    td = theta * RAD2DEG
    f = (
        P[I_LA1] * P[I_LB1] * math.cos(P[I_LB1] * td + P[I_LC1])
        + P[I_LA2] * P[I_LB2] * math.cos(P[I_LB2] * td + P[I_LC2])
        + P[I_LA3] * P[I_LB3] * math.cos(P[I_LB3] * td + P[I_LC3])
    )
    return P[I_LSCALE] * RAD2DEG * f


@jit(inline="always")
def dy_dtheta_slope(theta, P):
    """dy/dtheta of the four-bar linkage (:func:`dy_dtheta`'s value, its one home) and its
    derivative in theta: (dy/dtheta, d2y/dtheta2)."""
    l1, l2, b0 = P[I_L1], P[I_L2], P[I_B0]
    s, c = math.sin(theta + b0), math.cos(theta + b0)
    h = P[I_E] - l2 * s
    q = l1**2 - h**2
    root = math.sqrt(max(q, ROOT_FLOOR))
    droot = h * l2 * c / root if q > ROOT_FLOOR else 0.0  # dh/dtheta = -l2 c
    d = l2 * s - h * l2 * c / root
    dd = l2 * c + (l2 * c) ** 2 / root + h * l2 * s / root + h * l2 * c * droot / root**2
    return d, dd


@jit(inline="always")
def friction_slope(v, P):
    """The friction force (:func:`friction_force`'s value, its one home) and its derivative in
    v: (F, dF/dv)."""
    sgn = math.tanh(v / P[I_VSM])
    dsgn = (1.0 - sgn * sgn) / P[I_VSM]
    if P[I_FRICTION] > 0.5:  # stribeck, stick_slip
        ex = math.exp(-((v / P[I_VST]) ** 2))
        g = P[I_FC] + (P[I_FS] - P[I_FC]) * ex
        return g * sgn, g * dsgn - 2.0 * v / P[I_VST] ** 2 * (P[I_FS] - P[I_FC]) * ex * sgn
    return P[I_FC] * sgn, P[I_FC] * dsgn


@jit(inline="always")
def interp_slope(x, xp, fp):
    """The table's interpolation (:func:`interp`'s value, its one home) and its slope: (value,
    the slope of the segment :func:`bracket` picks; 0 where the ends are held)."""
    n = xp.shape[0]
    if x <= xp[0]:
        return fp[0], 0.0
    if x >= xp[n - 1]:
        return fp[n - 1], 0.0
    lo = bracket(x, xp)
    hi = lo + 1
    dx = xp[hi] - xp[lo]
    if dx == 0.0:
        return fp[lo], 0.0
    return fp[lo] + (fp[hi] - fp[lo]) * ((x - xp[lo]) / dx), (fp[hi] - fp[lo]) / dx


@jit(inline="always")
def command_slope(t, x, theta, dth, P, th_grid, iff_grid, times, values):
    """The command at one time (:func:`command_at`'s values, their one home: the law's, or the
    PID's with its feed-forward, gains, clipping and anti-windup) and the partial derivatives of
    the current and the integrator rate: (i, setpoint, dxi/dt, di/dy, di/dv, di/dxi,
    d(dxi/dt)/dy); ``dth`` = dtheta/dy at theta."""
    sp, i_set = law_value(t, P, times, values)
    if P[I_CLOSED] < 0.5 or not math.isnan(i_set):
        return i_set, sp, 0.0, 0.0, 0.0, 0.0, 0.0  # a current the law sets: no feedback
    v, xi = x[2], x[3]
    e = sp - (theta + P[I_SBIAS])
    if P[I_FF] < 0.5:
        ff = 0.0
    elif P[I_HAS_TARGET] > 0.5:
        ff = P[I_FFC]
    else:
        ff = interp(sp, th_grid, iff_grid)
    if P[I_NSCHED] > 0.0:
        kp, ki, kd = scheduled_gains(sp, P)  # of the setpoint (of t), not of the state
    else:
        kp, ki, kd = P[I_KP], P[I_KI], P[I_KD]
    d, dd = dy_dtheta_slope(theta, P)
    u = ff + kp * e + ki * xi - kd * v / d
    i = min(max(u, 0.0), P[I_IMAX])
    windup = (u >= P[I_IMAX] and e > 0) or (u <= 0.0 and e < 0)
    active = not (windup or ki == 0.0)
    dxi = e if active else 0.0
    dxi_dy = -dth if active else 0.0
    inside = 0.0 < u < P[I_IMAX]  # not clipped to 0 .. i_max: the current follows u
    di_dy = (kd * v * dd / (d * d) - kp) * dth if inside else 0.0
    di_dv = -kd / d if inside else 0.0
    di_dxi = ki if inside else 0.0
    return i, sp, dxi, di_dy, di_dv, di_dxi, dxi_dy


@jit(inline="always")
def jacobian_into(t, x, mode, P, th_grid, y_grid, iff_grid, times, values, out, jac):
    """:func:`rhs_into` at (t, x) into ``out`` (the same values, to the bit) and its Jacobian in x,
    analytic, into ``jac`` (5, 5): d out[i] / d x[j] on the branches rhs_into takes (one-sided at
    its kinks). The value repeats rhs_into's operations in its order (the step needs both, and
    they share the powers, roots and sines); ``tests/test_jacobian.py`` checks it equals
    rhs_into's to the bit and the Jacobian against differences, for every option, so a change
    to rhs_into fails there until this follows."""
    p2, y, v, ia = x[0], x[1], x[2], x[4]
    for r in range(5):
        for c in range(5):
            jac[r, c] = 0.0
    theta, dth = interp_slope(y, y_grid, th_grid)
    i_cmd, _sp, dxi, di_dy, di_dv, di_dxi, dxi_dy = command_slope(
        t, x, theta, dth, P, th_grid, iff_grid, times, values
    )  # fmt: skip
    tau = P[I_TAUTM]
    stuck = P[I_STUCK] > 0.5
    coil_is_ia = tau > 0 or stuck
    i_coil = ia if coil_is_ia else i_cmd
    x1 = gap(i_coil, P)
    b = root_k(p2, P)
    a_in, a_out = math.pi * P[I_D1] ** 2 / 4.0, area_curtain(x1, P)
    a_leak = math.pi * P[I_LEAK] ** 2 / 4.0
    qi, _, _ui, _dui_dp1, dui_dp2 = orifice_flow_slope(
        a_in, 0.0, P[I_C1], P[I_P1], P[I_TSUP], p2, P[I_T2], P[I_K], P[I_R], P[I_RC], P[I_P1K], b
    )  # fmt: skip
    qo, ql, uo, duo_dp2, _duo_dp0 = orifice_flow_slope(
        a_out, a_leak, P[I_C1], p2, P[I_T2], P[I_P0], P[I_T2], P[I_K], P[I_R], P[I_RC], b, P[I_P0K]
    )  # fmt: skip
    net = qi - qo
    dnet_dp2 = a_in * dui_dp2 - a_out * duo_dp2
    if P[I_LEAK] > 0.0:  # the leak: q_out's orifice at the leak's area
        net -= ql
        dnet_dp2 -= a_leak * duo_dp2
    dnet_di = -uo * area_curtain_slope(x1, P) * gap_slope(i_coil, P)
    if coil_is_ia:
        dn1, dn2, dn3, dn4 = 0.0, 0.0, 0.0, dnet_di
    else:
        dn1, dn2, dn3, dn4 = dnet_di * di_dy, dnet_di * di_dv, dnet_di * di_dxi, 0.0
    chamber = P[I_CHAMBER]
    g = 0.0  # d(dp2/dt) / d net: none where p2 is imposed (actuator_test: row 0 zero)
    if int(P[I_LAW]) == LAW_ACTUATOR_TEST:
        dp2 = profile_rate(t, P, times, values)
    elif chamber == CHAMBER_ISOTHERMAL:
        dp2 = P[I_R] * P[I_T2] / P[I_V] * net
        g = P[I_R] * P[I_T2] / P[I_V]
    elif chamber == CHAMBER_ADIABATIC:
        dp2 = P[I_K] * P[I_R] * P[I_T2] / P[I_V] * net
        g = P[I_K] * P[I_R] * P[I_T2] / P[I_V]
    else:
        vol = P[I_V] + P[I_A1] * y
        dp2 = P[I_NPOLY] * (P[I_R] * P[I_T2] * net - p2 * P[I_A1] * v) / vol
        g = P[I_NPOLY] * P[I_R] * P[I_T2] / vol
        jac[0, 0] = -P[I_NPOLY] * P[I_A1] * v / vol  # the moving piston's terms
        jac[0, 1] = -dp2 * P[I_A1] / vol
        jac[0, 2] = -P[I_NPOLY] * p2 * P[I_A1] / vol
    if g != 0.0:
        jac[0, 0] += g * dnet_dp2
        jac[0, 1] += g * dn1
        jac[0, 2] += g * dn2
        jac[0, 3] = g * dn3
        jac[0, 4] = g * dn4
    out[0] = dp2
    if MODE_MOVES[mode]:
        fr, dfr = friction_slope(v, P)
        out[1] = v
        out[2] = (drive_force(p2, y, theta, P) - P[I_BY] * v - fr) / P[I_MY]  # acceleration
        jac[1, 2] = 1.0
        jac[2, 0] = P[I_A1] / P[I_MY]
        jac[2, 1] = -(P[I_KY] + piston_load_slope(theta, P) * dth) / P[I_MY]
        jac[2, 2] = -(P[I_BY] + dfr) / P[I_MY]
    else:
        out[1] = 0.0
        out[2] = 0.0
    out[3] = dxi
    jac[3, 1] = dxi_dy
    if tau > 0 and not stuck:
        out[4] = (i_cmd - ia) / tau
        jac[4, 1] = di_dy / tau
        jac[4, 2] = di_dv / tau
        jac[4, 3] = di_dxi / tau
        jac[4, 4] = -1.0 / tau
    else:
        out[4] = 0.0


@jit()
def series_into(t, X, P0, PW, CH, th_grid, y_grid, iff_grid, times, values, x, out, full=True):
    """Twin of :func:`model.system.series_of`: rows Q1, Q2, gap, current, theta, F, M, setpoint,
    with the changes ``CH`` in effect at each sample (``PW``, ``x``: work arrays). ``full=False``
    fills only the rows the metrics read (current, theta), a study's run that keeps no series."""
    for k in range(t.shape[0]):
        P = params_at(t[k], t[k], P0, CH, PW)
        tau = P[I_TAUTM]
        for i in range(5):
            x[i] = X[i, k]
        theta = interp(x[1], y_grid, th_grid)
        i_cmd, sp, _ = command_at(t[k], x, theta, P, th_grid, iff_grid, times, values)
        i_coil = x[4] if (tau > 0 or P[I_STUCK] > 0.5) else i_cmd
        if not full:
            out[3, k] = i_coil
            out[4, k] = theta
            continue
        x1 = gap(i_coil, P)
        f = piston_load(theta, P)
        b = root_k(x[0], P)
        out[0, k] = q_in(x[0], P, b)
        out[1, k] = q_out(x[0], x1, P, b)
        out[2, k] = x1
        out[3, k] = i_coil
        out[4, k] = theta
        out[5, k] = f
        out[6, k] = f * dy_dtheta(theta, P)  # load_torque = load_force * dy/dtheta
        out[7, k] = sp


@jit(inline="always")
def net_drive(x, P, th_grid, y_grid):
    """Twin of :func:`model.system.net_drive`."""
    return drive_force(x[0], x[1], interp(x[1], y_grid, th_grid), P)


@jit(inline="always")
def guard(ev, x, P, th_grid, y_grid):
    """Twin of :func:`model.system.guard`: event ``ev``'s function at state x (model.hybrid)."""
    c = EV_COEF[ev]
    g = c[0] * x[1]
    if c[1] != 0.0:
        g += c[1] * net_drive(x, P, th_grid, y_grid)
    if c[4] != 0.0:
        g += c[4] * x[2] + c[5] * STICK_BAND * P[I_VSM]
    return g + c[2] * P[I_STROKE] + c[3] * P[I_FSTATIC]


@jit(inline="always")
def watched(ev, mode, P):
    """Twin of :func:`model.system.watched`: whether event ``ev`` is watched in ``mode``."""
    return EV_MODE[ev] == mode and (P[I_FRICTION] > 1.5 or not EV_STICKING[ev])


@jit()
def initial_mode(x, P, th_grid, y_grid):
    """Twin of :func:`model.system.initial_mode`: the mode of a piston at rest at x."""
    for m in range(MODE_MOVES.shape[0]):
        if MODE_MOVES[m] or (MODE_STICKING[m] and P[I_FRICTION] < 1.5):
            continue
        if MODE_REST[m, 0] * x[1] + MODE_REST[m, 1] * P[I_STROKE] > 0.0:
            continue
        held = True
        for ev in range(EV_MODE.shape[0]):
            if EV_MODE[ev] == m and guard(ev, x, P, th_grid, y_grid) > 0.0:
                held = False
        if held:
            return m
    return FREE


@jit(inline="always")
def enter(mode, x, P, th_grid, y_grid):
    """Twin of :func:`model.system.enter`: the reset on entering ``mode`` (in place)."""
    if MODE_KICK[mode] and P[I_FRICTION] > 1.5:
        band = STICK_BAND * P[I_VSM]
        if abs(x[2]) < band:
            x[2] = band if net_drive(x, P, th_grid, y_grid) >= 0.0 else -band


@jit(inline="always")
def _crossed(g0, g1, direction):
    if direction > 0:
        return g0 <= 0.0 <= g1
    return g0 >= 0.0 >= g1


@jit(inline="always")
def derive_into(P):
    """Fill the derived slots of ``P`` from its field slots (pack_params, and a run's changes)."""
    t0 = P[I_T0]
    P[I_TSUP] = P[I_T2] if math.isnan(t0) else t0
    P[I_RC] = critical_ratio(P[I_K])
    P[I_E] = P[I_L2] * math.sin(P[I_B0]) - P[I_L1] * math.sin(P[I_G0])
    P[I_KINV] = 1.0 / P[I_K]
    P[I_P1K] = P[I_P1] ** P[I_KINV]
    P[I_P0K] = P[I_P0] ** P[I_KINV]
    P[I_FSTATIC] = P[I_FS] if P[I_FRICTION] > 0.5 else P[I_FC]  # stribeck, stick_slip: Fs
    # the held load: a run slot's target (pack fills it, then derives again), computed once per
    # run and again after a change of the load fit (_apply_changes), never per step
    P[I_FTARGET] = load_force(P[I_TARGET], P)


# --- changes during a run (model.inputs) ----------------------------------------------------------
CH_SLOT, CH_T0, CH_T1, CH_V0, CH_V1 = range(5)  # the columns of a schedule table
_CHANGE_SLOTS = {
    **{name: i for name, (i, _) in _T.fields.items()},
    "current": I_CURRENT,
    "leak_d": I_LEAK,
    "sensor_bias": I_SBIAS,
    "motor_stuck": I_STUCK,
}
if set(HEALTHY) - set(_CHANGE_SLOTS):
    raise RuntimeError("model.compiled._CHANGE_SLOTS must give every input of model.faults.HEALTHY a slot")


def pack_schedule(schedule: Any) -> tuple[np.ndarray, np.ndarray]:
    """A :class:`model.inputs.Schedule` as the compiled path reads it: the table of rows (slot,
    t0, t1, v0, v1), in onset order, and the sorted time events."""
    if not schedule.rows:  # most runs: nothing changes
        return np.zeros((0, 5)), np.zeros(0)
    CH = np.array([[_CHANGE_SLOTS[r.name], r.t0, r.t1, r.v0, r.v1] for r in schedule.rows], dtype=float)
    return CH.reshape(-1, 5), np.array(schedule.breaks, dtype=float)


@jit(inline="always")
def params_at(t, t_seg, P, CH, PW):
    """Twin of :func:`model.system.context_at`: P with the changes in effect at time t in the
    segment that began at ``t_seg`` (the rows with onsets up to it; a later row of a slot
    overriding an earlier one), in ``PW``; P itself where there are no changes."""
    if CH.shape[0] == 0:
        return P
    _apply_changes(t, t_seg, P, CH, PW)
    return PW


@jit()
def _apply_changes(t, t_seg, P, CH, PW):
    # out of line: compiled once, not into each of the places that ask for the parameters
    for i in range(P.shape[0]):
        PW[i] = P[i]
    for r in range(CH.shape[0]):
        t0 = CH[r, CH_T0]
        if t0 > t_seg:
            continue
        t1 = CH[r, CH_T1]
        if t1 > t0:
            s = min(max((t - t0) / (t1 - t0), 0.0), 1.0)
            PW[int(CH[r, CH_SLOT])] = CH[r, CH_V0] + (CH[r, CH_V1] - CH[r, CH_V0]) * s
        else:
            PW[int(CH[r, CH_SLOT])] = CH[r, CH_V1]
    derive_into(PW)


@jit(inline="always")
def _has_ramps(CH):
    for r in range(CH.shape[0]):  # noqa: SIM110 (numba compiles no generator expressions here)
        if CH[r, CH_T1] > CH[r, CH_T0]:
            return True
    return False


# --- the hybrid driver ----------------------------------------------------------------------------
# the run's state: the integrator's slots first (model.rodas4), then the driver's
S_T, S_TEND, S_RTOL, S_HMAX, S_SEG0, S_TSEG, N_S = range(N_S_RODAS, N_S_RODAS + 7)
J_MODE, J_K, J_SEG, J_STALL, J_STATUS, J_NEV, J_NEWSEG, J_WRITTEN, J_ATTEMPTS, J_NBREAK, N_J = range(
    N_J_RODAS, N_J_RODAS + 11
)
ST_RUNNING, ST_DONE, ST_CHUNK, ST_FAILED, ST_CHATTER, ST_MAXSTEPS = range(6)
MAX_EVENTS = 2000


@jit(inline="always")
def _mode_rhs(t, x, data, out):
    """The right-hand side in the segment's mode with the segment's changes, as
    :func:`model.rodas4.step` calls it."""
    J, S, P, PW, CH, th_grid, y_grid, iff_grid, times, values = data
    Pt = params_at(t, S[S_TSEG], P, CH, PW)
    rhs_into(t, x, J[J_MODE], Pt, th_grid, y_grid, iff_grid, times, values, out)


@jit(inline="always")
def _mode_jacobian(fun, data, t, x, f0, f1, atol, skip, jac):
    """The value of :func:`_mode_rhs` into ``f0`` and its Jacobian (:func:`jacobian_into`,
    analytic), as :func:`model.rodas4.step` takes them: the columns ``skip`` zero, one evaluation
    of the right-hand side, ``fun`` not called."""
    J, S, P, PW, CH, th_grid, y_grid, iff_grid, times, values = data
    Pt = params_at(t, S[S_TSEG], P, CH, PW)
    jacobian_into(t, x, J[J_MODE], Pt, th_grid, y_grid, iff_grid, times, values, f0, jac)
    n = x.shape[0]
    for j in range(n):
        if skip[j]:
            for i in range(n):
                jac[i, j] = 0.0
    return 1


@jit(inline="always")
def _put(X_out, k, x):
    """Sample k of the output: the state x."""
    for i in range(x.shape[0]):
        X_out[i, k] = x[i]


@jit(inline="always")
def _put_state(x, xn):
    for i in range(x.shape[0]):
        x[i] = xn[i]


@jit(inline="always")
def _zero_columns(J, P, skip):
    """The Jacobian columns that are exactly zero, or multiply stage increments that are."""
    frozen = not MODE_MOVES[J[J_MODE]]
    skip[0] = False
    skip[1] = frozen
    skip[2] = frozen
    skip[3] = P[I_KI] == 0.0
    skip[4] = P[I_TAUTM] <= 0.0


@jit()
def _start_segment(S, J, x, t_eval, X_out):
    """A segment starts at S_T: its first samples, and the chatter guard (False: it chatters)."""
    J[J_NEWSEG] = 0
    J[J_SEG] += 1
    if J[J_SEG] > MAX_SEGMENTS or J[J_STALL] > MAX_STALLS:
        return False
    t = S[S_T]
    while J[J_K] < t_eval.shape[0] and t_eval[J[J_K]] <= t:
        _put(X_out, J[J_K], x)
        J[J_K] += 1
        J[J_WRITTEN] += 1
    return True


@jit(inline="always")
def _stop_status(S, J, max_samples, max_steps):
    """Why the chunk stops before the next step (ST_RUNNING: it does not)."""
    if S[S_T] >= S[S_TEND]:
        return ST_DONE
    if J[J_WRITTEN] >= max_samples:
        return ST_CHUNK
    if J[J_ATTEMPTS] >= max_steps:
        return ST_MAXSTEPS
    return ST_RUNNING


@jit(inline="always")
def _step_to_try(S, P):
    """The next step, within the run and landing on the step time (the command jumps there)."""
    t = S[S_T]
    h = min(S[S_H], S[S_HMAX], S[S_TEND] - t)
    t_step = P[I_TSTEP]
    if t < t_step < t + h:
        h = t_step - t
    return h


@jit()
def _locate(ev, t, h, g0, S, P, PW, CH, th_grid, y_grid, W):
    """Event ev's time in the step (t, t + h), by bisection on the dense output."""
    xi = W[XI]
    a, b = 0.0, 1.0
    ga = g0
    for _ in range(200):
        if (b - a) * h <= EVENT_TOL:
            break
        m = 0.5 * (a + b)
        dense(m, W, xi)
        gm = guard(ev, xi, params_at(t + m * h, S[S_TSEG], P, CH, PW), th_grid, y_grid)
        if (gm >= 0.0) == (ga >= 0.0) and gm != 0.0:
            a, ga = m, gm
        else:
            b = m
    return t + b * h


@jit(inline="always")
def _first_event(t, h, J, S, x, P, PW, CH, th_grid, y_grid, W):
    """The first event of the mode in the step from (t, x) to W[XN]: (time, ev), ev = -1 for none."""
    mode = J[J_MODE]
    hit_t = math.inf
    hit = -1
    for ev in range(EV_MODE.shape[0]):
        if not watched(ev, mode, P):
            continue
        g0 = guard(ev, x, params_at(t, S[S_TSEG], P, CH, PW), th_grid, y_grid)
        g1 = guard(ev, W[XN], params_at(t + h, S[S_TSEG], P, CH, PW), th_grid, y_grid)
        if not _crossed(g0, g1, EV_DIR[ev]):
            continue
        tr = t if g0 == 0.0 else _locate(ev, t, h, g0, S, P, PW, CH, th_grid, y_grid, W)
        if tr < hit_t:
            hit_t = tr
            hit = ev
    return hit_t, hit


@jit(inline="always")
def _write_samples(J, t, h, t_stop, exact, t_eval, X_out, W):
    """The output samples of the step up to t_stop (inclusive), from its dense output (or its
    end point where ``exact``)."""
    t_new = t + h
    xi = W[XI]
    while J[J_K] < t_eval.shape[0] and t_eval[J[J_K]] <= t_stop:
        tk = t_eval[J[J_K]]
        if exact and tk == t_new:
            _put(X_out, J[J_K], W[XN])
        else:
            dense((tk - t) / h, W, xi)
            _put(X_out, J[J_K], xi)
        J[J_K] += 1
        J[J_WRITTEN] += 1


@jit()
def _terminal_event(S, J, x, hit_t, ev, t, h, P, th_grid, y_grid, W, ev_t, ev_kind, BR):
    """Reset the state at event ``ev`` (model.hybrid.EVENTS), switch the mode, log the event,
    start a new segment (``P``: the parameters at the event)."""
    if J[J_NBREAK] < BR.shape[0] and BR[J[J_NBREAK]] == hit_t:  # a change's onset at that instant
        S[S_TSEG] = hit_t
        J[J_NBREAK] += 1
    xe = W[XI]
    dense((hit_t - t) / h, W, xe)
    J[J_STALL] = J[J_STALL] + 1 if hit_t - S[S_SEG0] < STALL_TIME else 0
    if not math.isnan(EV_IMPACT[ev]):  # an inelastic impact
        xe[1] = EV_IMPACT[ev] * P[I_STROKE]
        xe[2] = 0.0
    if EV_HALT[ev]:  # the piston stops where it is (it sticks, or turns)
        xe[2] = 0.0
    J[J_MODE] = EV_TO[ev] if EV_TO[ev] != REST else initial_mode(xe, P, th_grid, y_grid)
    enter(J[J_MODE], xe, P, th_grid, y_grid)
    nev = J[J_NEV]
    if nev < ev_t.shape[0]:
        ev_t[nev] = hit_t
        ev_kind[nev] = ev
    J[J_NEV] = nev + 1
    S[S_T] = hit_t
    S[S_SEG0] = hit_t
    for i in range(x.shape[0]):
        x[i] = xe[i]
    J[J_NEWSEG] = 1
    restart(S, J, h)


@jit()
def _time_event(S, J, x, tb, t, h, W, P, PW, CH, th_grid, y_grid, iff_grid, times, values):
    """A change's onset or a ramp's end within the step: the state there, the next segment's
    changes, the step history forgotten (the right-hand side jumps or kinks there)."""
    if tb == t + h:
        _put_state(x, W[XN])
    else:
        dense((tb - t) / h, W, x)
    Pb = params_at(tb, S[S_TSEG], P, CH, PW)
    stuck_before = Pb[I_STUCK] > 0.5
    i_before = command_at(tb, x, interp(x[1], y_grid, th_grid), Pb, th_grid, iff_grid, times, values)[0]
    S[S_T] = tb
    S[S_TSEG] = tb
    J[J_NBREAK] += 1
    Pa = params_at(tb, tb, P, CH, PW)
    if Pa[I_STUCK] > 0.5 and not stuck_before and Pa[I_TAUTM] <= 0.0:
        x[4] = i_before  # model.system.freeze_armature: a static armature stays where it is
    restart(S, J, h)


@jit(inline="always")
def _after_step(S, J, x, t, h, t_eval, X_out, ev_t, ev_kind, P, PW, CH, BR, th_grid, y_grid, W, tables):
    """What the accepted step t -> t + h ends in: an event, a change's time event, or its end;
    its output samples up to there."""
    hit_t, hit = _first_event(t, h, J, S, x, P, PW, CH, th_grid, y_grid, W)
    tb = BR[J[J_NBREAK]] if J[J_NBREAK] < BR.shape[0] else math.inf
    if hit >= 0 and hit_t <= tb:
        _write_samples(J, t, h, hit_t, False, t_eval, X_out, W)
        Pe = params_at(hit_t, S[S_TSEG], P, CH, PW)
        _terminal_event(S, J, x, hit_t, hit, t, h, Pe, th_grid, y_grid, W, ev_t, ev_kind, BR)
    elif tb <= t + h:
        _write_samples(J, t, h, tb, True, t_eval, X_out, W)
        iff_grid, times, values = tables
        _time_event(S, J, x, tb, t, h, W, P, PW, CH, th_grid, y_grid, iff_grid, times, values)
    else:
        _write_samples(J, t, h, t + h, True, t_eval, X_out, W)
        S[S_T] = t + h
        _put_state(x, W[XN])


@jit()
def integrate_chunk(
    S, J, x, atol, t_eval, X_out, ev_t, ev_kind, P, PW, CH, BR, th_grid, y_grid, iff_grid, times, values,
    W, piv, skip, max_samples, max_steps,
):  # fmt: skip
    """Advance the hybrid integration, writing samples of ``t_eval`` into ``X_out`` (5, n).

    Stops at the end of the run, or once ``max_samples`` new samples are written (after a whole
    step, so that resuming from ``S``, ``J``, ``x`` continues the same steps). Events are logged
    into ``ev_t`` / ``ev_kind`` (rows of :data:`model.hybrid.EVENTS`). ``CH``, ``BR``: the run's
    changes and their time events (:func:`pack_schedule`; ``PW`` a work copy of P); ``W``,
    ``piv``, ``skip``: the integrator's work arrays (:func:`model.rodas4.workspace`). Returns the
    status in ``J[J_STATUS]``.
    """
    data = (J, S, P, PW, CH, th_grid, y_grid, iff_grid, times, values)
    time_dependent = P[I_TIMEDEP] > 0.5 or _has_ramps(CH)
    J[J_STATUS] = ST_RUNNING
    J[J_WRITTEN] = 0
    J[J_ATTEMPTS] = 0
    while True:
        if J[J_NEWSEG] == 1 and not _start_segment(S, J, x, t_eval, X_out):
            J[J_STATUS] = ST_CHATTER
            return
        status = _stop_status(S, J, max_samples, max_steps)
        if status != ST_RUNNING:
            J[J_STATUS] = status
            return
        t = S[S_T]
        _zero_columns(J, params_at(t, S[S_TSEG], P, CH, PW), skip)
        left = max_steps - J[J_ATTEMPTS]
        outcome, h, made = rodas_step(
            _mode_rhs, _mode_jacobian, data, S, J, t, x, _step_to_try(S, P), atol, S[S_RTOL], skip,
            time_dependent, left, W, piv,
        )  # fmt: skip
        J[J_ATTEMPTS] += made
        if outcome != STEP_OK:
            J[J_STATUS] = ST_FAILED if outcome == STEP_TOO_SMALL else ST_MAXSTEPS
            return
        tables = (iff_grid, times, values)
        _after_step(S, J, x, t, h, t_eval, X_out, ev_t, ev_kind, P, PW, CH, BR, th_grid, y_grid, W, tables)


# --- the Python side: packing and the chunked driver ---------------------------------------------
_EMPTY = np.zeros(1)


def _ff_of_target(ctx: Any) -> float:
    """The feed-forward current of the target, the same for the whole run."""
    return float(ctx.ff_of_target)


def _tail_rows(sc: Any) -> int:
    """The rows of the schedule :func:`pack` appends to P: those of a schedule on a setpoint that
    moves (a closed loop without a target), else 0 (the gain slots hold the gains)."""
    c, law = sc.controller, sc.law
    if c.schedule is None or law.has_target or not law.closed_loop:
        return 0
    return len(c.schedule)


def _gain_slot(sc: Any, k: int) -> float:
    """Gain k (kp, ki, kd) of the gain slots: the scalar gain; under a schedule, its gain at the
    target (a law with a target holds the setpoint there); under a schedule in P's tail, NaN for
    kp and kd (not read) and the largest ki for ki (whether the integrator's column is zero)."""
    c = sc.controller
    if c.schedule is None:
        return float((c.kp, c.ki, c.kd)[k])
    if not _tail_rows(sc):
        return float(c.gains(float(sc.target))[k])
    return float(np.max(c.table()[2])) if k == 1 else math.nan


def _shape_number(profile: Any) -> float:
    return 0.0 if profile is None else float(SHAPES.index(profile.shape))


# the field slots: those whose value is a number, read in one call, and those converted one by one
_PLAIN = [(i, name) for name, (i, convert) in _T.fields.items() if convert is float]
_PLAIN_SLOTS = np.array([i for i, _ in _PLAIN], dtype=np.int64)
_PLAIN_READ = operator.attrgetter(*(name for _, name in _PLAIN))
_CONVERTED = tuple((i, name, convert) for name, (i, convert) in _T.fields.items() if convert is not float)


def pack_params(p: ServoParams) -> np.ndarray:
    """The parameter part of ``P`` for a :class:`~model.params.ServoParams` (scenario part zero)."""
    P = np.zeros(N_P)
    P[_PLAIN_SLOTS] = _PLAIN_READ(p)  # numbers (float, int) as numpy converts them: float(v)
    for i, name, convert in _CONVERTED:
        P[i] = convert(getattr(p, name))
    derive_into(P)
    return P


_pack_params_cached = functools.lru_cache(maxsize=256)(pack_params)


_SCENARIO_SLOTS = np.array([i for i, _ in _T.scenario_slots], dtype=np.int64)
_SCENARIO_VALUES: dict[int, tuple[Any, np.ndarray]] = {}  # id(sc): (sc, its slots' values)


def _scenario_values(sc: Any) -> np.ndarray:
    """The values of the scenario slots for ``sc`` (a frozen Scenario), computed once per
    scenario object: the cases of a study share one."""
    hit = _SCENARIO_VALUES.get(id(sc))
    if hit is not None and hit[0] is sc:
        return hit[1]
    values = np.array([source(sc) for _, source in _T.scenario_slots], dtype=float)
    values.flags.writeable = False
    if len(_SCENARIO_VALUES) >= 64:
        _SCENARIO_VALUES.clear()
    _SCENARIO_VALUES[id(sc)] = (sc, values)
    return values


def pack(ctx: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The parameter vector ``P`` and the profile table of a :class:`model.system.Context`."""
    P = _pack_params_cached(ctx.p).copy()
    P[_SCENARIO_SLOTS] = _scenario_values(ctx.sc)
    for i, source in _T.run_slots:
        P[i] = source(ctx)
    derive_into(P)  # the derived slots that read a run slot (the held load at the target)
    if P[I_NSCHED] > 0:
        P = np.concatenate([P, ctx.sc.controller.table().ravel()])  # the schedule (scheduled_gains)
    pr = ctx.sc.profile
    if pr is not None and pr.shape == "table":
        return P, np.asarray(pr.times, dtype=float), np.asarray(pr.values, dtype=float)
    return P, _EMPTY, _EMPTY


def start_mode(ctx: Any, x: np.ndarray, t0: float = 0.0) -> int:
    """The mode of a piston at rest at state x at the start ``t0`` of a run
    (:func:`initial_mode`, the twin of :func:`model.system.initial_mode`, over P with the changes
    in effect then): the compiled path starts in the mode its own guards hold."""
    P = ctx.packed[0]
    CH = ctx.packed_schedule[0]
    if CH.shape[0]:
        PW = np.empty_like(P)
        _apply_changes(t0, t0, P, CH, PW)
        P = PW
    return int(initial_mode(np.asarray(x, dtype=float), P, ctx.theta_grid, ctx.y_grid))


def sample_times(t: Any) -> np.ndarray:
    """``t`` as the compiled functions take sample times: contiguous float64, read-only (a view;
    the caller's array is left as it was). numba compiles one machine code per argument type, and
    a writable array is another type than a read-only one: the cached output grid
    (:func:`model.system.time_grid`) is read-only, and a live session's or a caller's own times
    would otherwise compile the whole driver a second time (half a minute, in that process)."""
    v = np.ascontiguousarray(t, dtype=float).view()
    v.flags.writeable = False
    return v


class CompiledRun:
    """One hybrid integration on the compiled path, advanced chunk by chunk.

    ``advance(max_samples)`` returns the next samples ``(t, X)`` (X of shape (5, n), stroke not
    yet clipped); ``done`` tells whether the run reached its end. ``status`` is one of
    ``ST_*``; events and counters are in ``events()`` and ``stats()``.
    """

    def __init__(  # type: ignore[no-untyped-def]
        self, ctx, x0: np.ndarray, mode0: int, t_eval: np.ndarray, atol: np.ndarray, t0: float = 0.0
    ) -> None:
        sv = ctx.sc.solver
        self.P, self.times, self.values = ctx.packed
        self.th, self.yg, self.iff = ctx.theta_grid, ctx.y_grid, ctx.iff_table
        self.t_eval = sample_times(t_eval)
        self.X = np.empty((5, self.t_eval.size))
        self.x = np.array(x0, dtype=float)
        self.atol = np.ascontiguousarray(atol, dtype=float)
        self.S = np.zeros(N_S)
        self.S[S_T] = t0
        self.S[S_SEG0] = t0
        self.S[S_H] = 1e-5 if sv.max_step is None else min(1e-5, sv.max_step)
        self.S[S_TEND] = float(self.t_eval[-1])
        self.S[S_RTOL] = sv.rtol
        self.S[S_HMAX] = math.inf if sv.max_step is None else sv.max_step
        self.J = np.zeros(N_J, dtype=np.int64)
        self.J[J_MODE] = mode0
        self.J[J_NEWSEG] = 1
        self.ev_t = np.zeros(MAX_EVENTS)
        self.ev_kind = np.zeros(MAX_EVENTS, dtype=np.int64)
        self.W, self.piv, self.skip = workspace(5)
        self.CH, self.BR = ctx.packed_schedule
        self.PW = np.empty_like(self.P)
        self.S[S_TSEG] = t0  # the changes with onsets up to the start act from it
        self.J[J_NBREAK] = int(np.searchsorted(self.BR, t0, side="right"))
        self.done = False

    @property
    def status(self) -> int:
        return int(self.J[J_STATUS])

    def advance(self, max_samples: int, max_steps: int = 2_000_000) -> tuple[np.ndarray, np.ndarray]:
        k0 = int(self.J[J_K])
        integrate_chunk(
            self.S, self.J, self.x, self.atol, self.t_eval, self.X, self.ev_t, self.ev_kind,
            self.P, self.PW, self.CH, self.BR, self.th, self.yg, self.iff, self.times, self.values,
            self.W, self.piv, self.skip,
            max_samples, max_steps,
        )  # fmt: skip
        st = int(self.J[J_STATUS])
        self.done = st != ST_CHUNK
        k1 = int(self.J[J_K])
        return self.t_eval[k0:k1], self.X[:, k0:k1]

    def events(self) -> list[dict[str, object]]:
        n = min(int(self.J[J_NEV]), MAX_EVENTS)
        return [{"t": float(self.ev_t[j]), "event": EVENT_NAMES[int(self.ev_kind[j])]} for j in range(n)]

    def stats(self) -> dict[str, int]:
        return {
            "nfev": int(self.J[J_NFEV]),
            "segments": int(self.J[J_SEG]),
            "steps": int(self.J[J_NSTEP]),
            "rejected": int(self.J[J_NREJ]),
        }
