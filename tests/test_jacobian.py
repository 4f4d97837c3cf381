"""The analytic Jacobian of the compiled right-hand side (:func:`model.compiled.jacobian_into`)
against central differences of :func:`model.compiled.rhs_into`, and the value it gives with it
against rhs_into's (equal to the bit), over every option the right-hand side has, and the
integrator that steps with it (the driver's whole runs against the scipy reference are
``tests/test_fast_accuracy.py``'s).

The options are P's slots, set over the full product (chamber x friction x load model x nozzle
area x leak x torque motor lag / stuck armature) for each command law (open loop, a current
profile, the p2 profile of actuator_test, the closed loop with and without feed-forward, with an
integral term, a sensor bias and a gain schedule), at seeded random states that reach every
branch of the flows (choked, subsonic, the linear region near r = 1 at either orifice, reverse
flow), of the gap (closed, clipped), of the current's clip to 0 .. i_max and of the integrator's
anti-windup, in moving and frozen modes. An entry is compared where the forward and the backward
differences agree (a kink of the right-hand side is not within the difference step), to
``REL`` of its own size or of its row's scale (``max_k |J_ik| s_k / s_j``, s the states' scales).
"""

from __future__ import annotations

import itertools
import math
import zlib

import numpy as np
import pytest

from model import Scenario, ServoParams
from model import compiled as C
from model.hybrid import MODE_MOVES, MODES
from model.system import make_context

REL = 1e-5  # the analytic Jacobian against central differences, relative (see the docstring)
KINK = 1e-3  # forward and backward differences further apart than this (relative): a kink, skipped
STEP = 1e-6  # the central difference's step, relative to the state's scale
SCHEDULE = [
    {"setpoint": "40 deg", "kp": "1 mA/deg", "ki": "0.2 mA/(deg*s)", "kd": "0.1 mA/(deg/s)"},
    {"setpoint": "80 deg", "kp": "3 mA/deg", "ki": "0.6 mA/(deg*s)", "kd": "0.13 mA/(deg/s)"},
]
SCENARIOS = {
    "current_step": Scenario(kind="current_step", current="30 mA", t_step=0.2),
    "profile_current": Scenario(kind="profile", profile={"of": "current", "shape": "ramp", "end": "40 mA"}),
    "actuator_test": Scenario(
        kind="actuator_test", profile={"of": "p2", "shape": "ramp", "start": 101325.0, "end": 170e3}
    ),
    "feedforward_step": Scenario(kind="feedforward_step", target="80 deg"),
    "angle_step_pid": Scenario(
        kind="angle_step", target="60 deg", t_step=0.1, controller={"ki": "0.5 mA/(deg*s)"}
    ),
    "angle_step_no_ff": Scenario(kind="angle_step", target="80 deg", controller={"feedforward": False}),
    "angle_step_schedule": Scenario(kind="angle_step", target="70 deg", controller={"schedule": SCHEDULE}),
    "setpoint_schedule": Scenario(
        kind="profile",
        profile={
            "of": "setpoint",
            "shape": "sine",
            "offset": "60 deg",
            "amplitude": "10 deg",
            "frequency": 1.0,
        },
        controller={"schedule": SCHEDULE},
    ),
    "setpoint_table": Scenario(
        kind="profile",
        profile={
            "of": "setpoint",
            "shape": "table",
            "times": [0, 1, 2],
            "values": ["50 deg", "70 deg", "65 deg"],
        },
        controller={"ki": "0.5 mA/(deg*s)"},
    ),
}
# the plant's options, as P's slots: (chamber, friction, load held, bore limited, leak, tau, stuck)
CHAMBERS = (C.CHAMBER_ISOTHERMAL, C.CHAMBER_POLYTROPIC, C.CHAMBER_ADIABATIC)
FRICTIONS = (C.FRICTION_SMOOTH, C.FRICTION_STRIBECK, C.FRICTION_STICK_SLIP)
MOTORS = ((0.0, 0.0), (0.005, 0.0), (0.0, 1.0), (0.005, 1.0))  # (tau_tm, motor_stuck)
OPTIONS = list(itertools.product(CHAMBERS, FRICTIONS, (0.0, 1.0), (0.0, 1.0), (0.0, 0.3e-3), MOTORS))


def _rhs(t, x, mode, P, ctx, tables):
    out = np.empty(5)
    C.rhs_into(t, x, mode, P, ctx.theta_grid, ctx.y_grid, ctx.iff_table, *tables, out)
    return out


def _states(rng, p, ctx, n):
    """n random states (and modes) over the branches (see the module's docstring)."""
    p0, p1, stroke = p.p0, p.p1, ctx.stroke
    for _ in range(n):
        kind = rng.integers(4)
        if kind == 0:
            p2 = p0 * (1.0 + rng.uniform(-5e-4, 5e-4))  # the curtain's linear region (and reverse)
        elif kind == 1:
            p2 = p1 * (1.0 + rng.uniform(-5e-4, 5e-4))  # the orifice's linear region (and reverse)
        else:
            p2 = rng.uniform(0.6 * p0, 1.05 * p1)  # choked, subsonic, reverse
        y = rng.uniform(-0.05, 1.05) * stroke
        if np.min(np.abs(ctx.y_grid - y)) < 3 * STEP * stroke:  # a node of theta(y) in the stencil
            y += 6 * STEP * stroke
        v = rng.uniform(-5.0, 5.0) * p.v_smooth if rng.random() < 0.5 else rng.uniform(-0.3, 0.3)
        xi = rng.uniform(-0.5, 0.5)
        ia = rng.uniform(-0.1, 1.2) * p.i_max
        mode = int(rng.integers(len(MODES))) if rng.random() < 0.3 else C.FREE
        yield rng.uniform(0.0, 3.0), np.array([p2, y, v, xi, ia]), mode


def _compare(t, x, mode, P, ctx, tables):
    """(entries compared, entries skipped at kinks); asserts the compared ones agree."""
    jac, value = np.empty((5, 5)), np.empty(5)
    C.jacobian_into(t, x, mode, P, ctx.theta_grid, ctx.y_grid, ctx.iff_table, *tables, value, jac)
    assert np.all(np.isfinite(jac))
    f0 = _rhs(t, x, mode, P, ctx, tables)
    assert np.array_equal(value, f0), (value, f0)  # the value: rhs_into's, to the bit
    s = np.array([abs(x[0]), ctx.stroke, max(abs(x[2]), 1e-2), max(abs(x[3]), 1e-2), max(abs(x[4]), 1e-3)])
    fwd, bwd = np.empty((5, 5)), np.empty((5, 5))
    for j in range(5):
        d = STEP * s[j]
        xp, xm = x.copy(), x.copy()
        xp[j] += d
        xm[j] -= d
        fwd[:, j] = (_rhs(t, xp, mode, P, ctx, tables) - f0) / d
        bwd[:, j] = (f0 - _rhs(t, xm, mode, P, ctx, tables)) / d
    central = 0.5 * (fwd + bwd)
    row = np.max(np.abs(central) * s, axis=1, keepdims=True) / s  # the row's scale, per column
    smooth = np.abs(fwd - bwd) <= KINK * (np.abs(central) + row) + 1e-300
    tol = REL * (np.abs(central) + row) + 1e-300
    bad = smooth & (np.abs(jac - central) > tol)
    if np.any(bad):
        i, j = np.argwhere(bad)[0]
        pytest.fail(
            f"d out[{i}] / d x[{j}] at t={t!r}, x={x.tolist()!r}, mode={mode}: analytic {jac[i, j]!r}, "
            f"central {central[i, j]!r} (tolerance {tol[i, j]:.3g})"
        )
    if not MODE_MOVES[mode]:
        assert np.all(jac[1:3] == 0.0)  # a frozen mode: the mechanics do not move
    return int(smooth.sum()), int((~smooth).sum())


@pytest.mark.parametrize("preset", ["paper", "physical"])
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_analytic_jacobian_matches_central_differences(name, preset):
    p = ServoParams() if preset == "paper" else ServoParams.preset("physical")
    ctx = make_context(p, SCENARIOS[name])
    P0, times, values = C.pack(ctx)
    rng = np.random.default_rng(zlib.crc32(f"{name}/{preset}".encode()))
    compared = skipped = 0
    for chamber, friction, held, bore, leak, (tau, stuck) in OPTIONS:
        P = P0.copy()
        P[C.I_CHAMBER], P[C.I_FRICTION], P[C.I_HELD], P[C.I_BORE] = chamber, friction, held, bore
        P[C.I_LEAK], P[C.I_TAUTM], P[C.I_STUCK] = leak, tau, stuck
        P[C.I_SBIAS] = rng.choice([0.0, 0.05])
        C.derive_into(P)
        for t, x, mode in _states(rng, p, ctx, 4):
            c, k = _compare(t, x, mode, P, ctx, (times, values))
            compared += c
            skipped += k
    assert skipped < 0.02 * compared  # nearly every entry is compared


def test_jacobian_is_one_sided_at_a_kink():
    """At a node of the theta(y) table the slope is that of the segment bracket picks (above)."""
    ctx = make_context(ServoParams(), SCENARIOS["angle_step_no_ff"])
    P, times, values = C.pack(ctx)
    yg, th = ctx.y_grid, ctx.theta_grid
    k = yg.size // 2
    x = np.array([150e3, yg[k], 0.0, 0.0, 0.0])
    jac = np.empty((5, 5))
    C.jacobian_into(1.0, x, C.FREE, P, th, yg, ctx.iff_table, times, values, np.empty(5), jac)
    assert C.interp_slope(yg[k], yg, th)[1] == pytest.approx((th[k + 1] - th[k]) / (yg[k + 1] - yg[k]))
    assert math.isfinite(jac[0, 1]) and math.isfinite(jac[2, 1])
