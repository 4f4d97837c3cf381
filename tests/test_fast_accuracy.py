"""The compiled path: each scalar twin against its component function, and whole runs against a
tight reference (scipy Radau, rtol 1e-10) within 0.05 kPa on p2 and 0.02 deg on theta."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from model import Scenario, ServoParams, simulate
from model import compiled as C
from model.actuator import acceleration, drive_force, friction_force, spring_force
from model.aero import load_force
from model.flow import area_curtain, critical_ratio, flow_function, orifice_flow, q_in, q_out, static_pressure
from model.hybrid import MODES
from model.linkage import dy_dtheta
from model.system import command, make_context, rhs
from model.torque_motor import gap

PRESETS = [ServoParams(), ServoParams.preset("physical")]
REL = 1e-12


def _P(p, sc=None):
    ctx = make_context(p, sc or Scenario(kind="angle_step"))
    return ctx, *C.pack(ctx)


@pytest.mark.parametrize("k", [1.05, 1.4, 1.67])
def test_flow_function_twin(k):
    assert C.critical_ratio(k) == pytest.approx(critical_ratio(k), rel=REL)
    for r in np.concatenate([np.linspace(-0.1, 1.1, 241), [critical_ratio(k), 0.999, 0.9995, 1.0]]):
        assert C.flow_function(r, k) == pytest.approx(float(flow_function(r, k)), rel=1e-12, abs=1e-15)
        assert C.flow_function(r, k, critical_ratio(k)) == pytest.approx(
            float(flow_function(r, k)), rel=1e-12, abs=1e-15
        )


def test_orifice_flow_twin():
    rng = np.random.default_rng(1)
    for _ in range(300):
        pa, pb = rng.uniform(5e4, 4e5, 2)
        ta, tb = rng.uniform(250, 600, 2)
        area = rng.uniform(0, 1e-5)
        want = float(orifice_flow(area, 0.6, pa, ta, pb, tb, 1.4, 287.0))
        got = C.orifice_flow(area, 0.6, pa, ta, pb, tb, 1.4, 287.0)
        assert got == pytest.approx(want, rel=REL, abs=1e-20)
    assert C.orifice_flow(1e-6, 0.6, 1e5, 300.0, 1e5, 300.0, 1.4, 287.0) == 0.0


@pytest.mark.parametrize("p", PRESETS)
def test_component_twins(p):
    ctx, P, _, _ = _P(p)
    for p2 in np.linspace(p.p0 * 0.9, p.p1 * 1.1, 25):
        b = C.root_k(p2, P)  # the shared p2^(1/k) of the rhs: a division instead of a power
        for x1 in (0.0, 1e-5, 5e-5, 9.5e-5, p.d2):
            want = float(q_out(p2, x1, p))
            assert C.q_out(p2, x1, P) == pytest.approx(want, rel=REL, abs=1e-20)
            assert C.q_out(p2, x1, P, b) == pytest.approx(want, rel=REL, abs=1e-20)
        assert C.q_in(p2, P) == pytest.approx(float(q_in(p2, p)), rel=REL, abs=1e-20)
        assert C.q_in(p2, P, b) == pytest.approx(float(q_in(p2, p)), rel=REL, abs=1e-20)
    for i in np.linspace(0, 0.1, 21):
        assert C.gap(i, P) == pytest.approx(float(gap(i, p)), rel=REL, abs=1e-18)
    for th in np.linspace(0, math.pi / 2, 31):
        assert C.load_force(th, P) == pytest.approx(float(load_force(th, p)), rel=REL, abs=1e-12)
        assert C.dy_dtheta(th, P) == pytest.approx(float(dy_dtheta(th, p)), rel=REL)
    for v in np.linspace(-0.2, 0.2, 41):
        assert C.friction_force(v, P) == pytest.approx(float(friction_force(v, p)), rel=REL, abs=1e-12)
    for y in np.linspace(0, ctx.stroke, 11):
        th = float(ctx.theta(y))
        assert C.interp(y, ctx.y_grid, ctx.theta_grid) == pytest.approx(th, rel=REL, abs=1e-15)
        assert C.spring_force(y, P) == pytest.approx(float(spring_force(y, p)), rel=REL)
        for p2 in (1.2e5, 1.6e5):
            assert C.drive_force(p2, y, th, P) == pytest.approx(float(drive_force(p2, y, th, p)), rel=1e-9)
            for v in (-0.05, 0.0, 0.01):
                want = float(acceleration(p2, y, v, th, p))
                assert C.acceleration(p2, y, v, th, P) == pytest.approx(want, rel=1e-9, abs=1e-9)
    for x1 in (2e-5, 6e-5, 9e-5):
        assert C.static_pressure(x1, P) == pytest.approx(float(static_pressure(x1, p)), rel=1e-12)


SCENARIOS = [
    Scenario(kind="feedforward_step", target="80 deg"),
    Scenario(kind="angle_step", target="80 deg", controller={"ki": "0.5 mA/(deg*s)"}),
    Scenario(kind="current_step", current="30 mA", t_step=0.2),
    Scenario(kind="angle_step", target="60 deg", t_step=0.1, initial_current="5 mA", start="equilibrium"),
    Scenario(
        kind="profile",
        profile={"of": "setpoint", "shape": "sine", "offset": "60 deg", "amplitude": "5 deg"},
    ),
    Scenario(kind="profile", profile={"of": "current", "shape": "ramp", "start": "0 mA", "end": "40 mA"}),
    Scenario(
        kind="profile",
        profile={
            "of": "setpoint",
            "shape": "table",
            "times": [0, 1, 2],
            "values": ["50 deg", "70 deg", "65 deg"],
        },
    ),
    Scenario(
        kind="actuator_test",
        profile={"of": "p2", "shape": "table", "times": [0, 1, 2], "values": [101325.0, 160e3, 130e3]},
    ),
    Scenario(kind="actuator_test", profile={"of": "p2", "shape": "sine", "offset": 140e3, "amplitude": 2e4}),
    Scenario(kind="actuator_test", profile={"of": "p2", "shape": "ramp", "start": 101325.0, "end": 170e3}),
]


@pytest.mark.parametrize("p", PRESETS, ids=["paper", "physical"])
@pytest.mark.parametrize("sc", SCENARIOS, ids=lambda s: s.kind)
def test_rhs_and_command_twins(p, sc):
    ctx, P, times, values = _P(p, sc)
    rng = np.random.default_rng(2)
    out = np.empty(5)
    for _ in range(40):
        x = np.array([rng.uniform(p.p0, p.p1), rng.uniform(0, ctx.stroke), rng.uniform(-0.2, 0.2), 0.0, 0.02])
        x[3] = rng.uniform(-0.1, 0.1)
        t = rng.uniform(0, 3)
        for mode in range(len(MODES)):
            C.rhs_into(t, x, mode, P, ctx.theta_grid, ctx.y_grid, ctx.iff_grid, times, values, out)
            want = rhs(t, x, ctx, mode)
            np.testing.assert_allclose(out, want, rtol=1e-9, atol=1e-12)
        th = float(ctx.theta(x[1]))
        i, sp, dxi = C.command_at(t, x, th, P, ctx.theta_grid, ctx.iff_grid, times, values)
        wi, wsp, wdxi = command(t, x, ctx)
        assert i == pytest.approx(float(wi), rel=1e-9, abs=1e-15)
        assert dxi == pytest.approx(float(wdxi), rel=1e-9, abs=1e-15)
        assert (math.isnan(sp) and np.isnan(wsp)) or sp == pytest.approx(float(wsp), rel=1e-12)


TIGHT_ATOL = {"p2": 1e-3, "y": 1e-10, "v": 1e-9, "xi": 1e-9, "i": 1e-10}  # 1000x below the defaults


def _reference(p, sc, method="Radau"):
    update: dict = {"method": method, "rtol": 1e-10}
    if p.friction == "stick_slip":
        # a chain of stick-slip events carries the tolerances along: the reference needs the
        # absolute ones tight too (LSODA at its default atol is 80 Pa off the converged run)
        update["atol"] = TIGHT_ATOL
    solver = sc.solver.model_copy(update=update)
    return simulate(p, sc.model_copy(update={"solver": solver}))


def _assert_close(fast, ref):
    assert np.max(np.abs(fast["p2"] - ref["p2"])) <= 50.0  # 0.05 kPa
    assert np.degrees(np.max(np.abs(fast["theta"] - ref["theta"]))) <= 0.02
    assert [e["event"] for e in fast.events] == [e["event"] for e in ref.events]


@pytest.mark.parametrize("kind", ["feedforward_step", "angle_step"])
def test_fast_path_matches_tight_reference_paper(kind):
    """The benchmark runs: paper preset, 3 s, rtol 1e-6, atol 1 Pa, 1e-7 m, 1e-6 m/s."""
    p = ServoParams()
    sc = Scenario(kind=kind, target="80 deg", t_end=3.0)
    fast = simulate(p, sc)
    assert fast.stats.get("method") == "Rodas4"
    _assert_close(fast, _reference(p, sc))


@pytest.mark.parametrize(
    ("p", "sc", "method"),
    [
        # scipy's Radau and BDF stop on NaNs here (their numerical Jacobian steps the armature
        # and Stribeck states far out): the tight reference is LSODA at rtol 1e-10 instead
        (ServoParams.preset("physical"), Scenario(kind="angle_step", target="70 deg", t_end=2.0), "LSODA"),
        (ServoParams(), Scenario(kind="current_step", current="100 mA", t_end=1.5), "Radau"),  # open stop
        (
            ServoParams(V="75 mL", d1="0.75 mm"),
            Scenario(kind="angle_step", target="60 deg", t_end=3.0),
            "Radau",
        ),
        (ServoParams(), SCENARIOS[4].model_copy(update={"t_end": 2.0}), "Radau"),
    ],
    ids=["physical", "open-stop", "other-valve", "sine-setpoint"],
)
def test_fast_path_matches_tight_reference_elsewhere(p, sc, method):
    _assert_close(simulate(p, sc), _reference(p, sc, method))


def test_chunked_run_equals_whole_run():
    """Stopping after every few samples and resuming gives the very same numbers."""
    p, sc = ServoParams(), Scenario(kind="angle_step", target="80 deg", t_end=1.0)
    whole = simulate(p, sc)
    from model import iter_simulation

    chunks = list(iter_simulation(p, sc))
    assert len(chunks) > 2
    for name in ("p2", "y", "v", "theta", "current"):
        np.testing.assert_array_equal(np.concatenate([c[name] for c in chunks]), whole[name])


def test_batch_rows_equal_run_case_rows():
    from model.batch import run_cases
    from model.sweeps import run_case

    base, sc = ServoParams(), Scenario(kind="feedforward_step", target="80 deg", t_end=1.0)
    # the third cannot reach 80 deg, the fourth is out of range, the fifth gives d2 out of range
    cases = [
        {"d1": 0.75e-3},
        {"V": 25e-6, "T2": 400.0},
        {"d1": 0.1e-3},
        {"V": 1.0},
        {"d1": 4e-3},
        {"V": "75 mL"},
    ]
    for hold in ((), ("n",)):
        rows = run_cases(base.model_dump(), cases, sc.model_dump(), hold)
        for case, row in zip(cases, rows, strict=True):
            assert row == run_case((base.model_dump(), case, sc.model_dump(), hold, False))
    assert [r["ok"] for r in rows] == [True, True, False, False, False, True]


def test_advance_in_ticks_follows_simulate():
    """Live sessions: many short advances end where one run ends (to the tolerance)."""
    from model.system import advance, initial_mode, initial_state

    p, sc = ServoParams(), Scenario(kind="angle_step", target="80 deg", t_end=1.5)
    ctx = make_context(p, sc)
    x, mode, t, h, events = initial_state(ctx), 0, 0.0, None, []
    mode = initial_mode(x, ctx)
    for _ in range(90):
        x, mode, ev, h = advance(ctx, x, mode, t, t + 1 / 60, h)
        events += ev
        t += 1 / 60
    r = simulate(p, sc)
    assert abs(x[0] - r["p2"][-1]) <= 50.0
    assert math.degrees(abs(float(ctx.theta(x[1])) - r["theta"][-1])) <= 0.02
    assert [e["event"] for e in events] == [e["event"] for e in r.events]


@pytest.mark.parametrize("p", [*PRESETS, ServoParams(d1="0.25 mm", d2="0.175 mm"), ServoParams(p1="300 kPa")])
def test_context_tables_equal_the_component_functions(p):
    from model.actuator import holding_pressure
    from model.linkage import y_of_theta
    from model.system import feedforward_current

    ctx = make_context(p, Scenario(kind="current_step", current="10 mA"))
    th = ctx.theta_grid
    np.testing.assert_allclose(ctx.y_grid, y_of_theta(th, p), rtol=1e-12, atol=1e-15)
    raw = feedforward_current(th, p)
    p_lo = static_pressure(gap(0.0, p), p)
    want = np.where(np.isnan(raw), np.where(holding_pressure(th, p) <= p_lo, 0.0, p.i_max), raw)
    np.testing.assert_allclose(ctx.iff_grid, want, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("p", PRESETS, ids=["paper", "physical"])
@pytest.mark.parametrize("sc", SCENARIOS, ids=lambda s: s.kind)
def test_series_twin(p, sc):
    from model.system import series_compiled, series_of

    ctx = make_context(p, sc)
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(0, 3, 50))
    X = np.vstack(
        [
            rng.uniform(p.p0, p.p1, 50),
            rng.uniform(0, ctx.stroke, 50),
            rng.uniform(-0.2, 0.2, 50),
            rng.uniform(-0.1, 0.1, 50),
            rng.uniform(0, 0.05, 50),
        ]
    )
    want, got = series_of(t, X, ctx), series_compiled(t, X, ctx)
    assert set(got) == set(want)
    for name in want:
        np.testing.assert_allclose(got[name], want[name], rtol=1e-9, atol=1e-15, err_msg=name)


@pytest.mark.parametrize("method", ["Rodas4", "LSODA"])
def test_advance_on_either_path_follows_simulate(method):
    """The one hybrid driver of each path, stepped in ticks, ends where a whole run ends."""
    from model.system import advance, initial_mode, initial_state

    p = ServoParams()
    sc = Scenario(kind="current_step", current="100 mA", t_end=1.5)  # reaches the open stop
    ctx = make_context(p, sc)
    x = initial_state(ctx)
    mode, t, h, events = initial_mode(x, ctx), 0.0, None, []
    for _ in range(45):
        x, mode, ev, h = advance(ctx, x, mode, t, t + 1 / 30, h, method=method)
        events += ev
        t += 1 / 30
    r = _reference(p, sc)
    assert abs(x[0] - r["p2"][-1]) <= 50.0
    assert math.degrees(abs(float(ctx.theta(x[1])) - r["theta"][-1])) <= 0.02
    assert [e["event"] for e in events] == [e["event"] for e in r.events]
    assert mode == C.HIGH


@pytest.mark.parametrize("p", PRESETS, ids=["paper", "physical"])
def test_guard_and_initial_mode_twins(p):
    from model.hybrid import EVENTS
    from model.system import guard, initial_mode

    ctx, P, _, _ = _P(p)
    rng = np.random.default_rng(4)
    for _ in range(200):
        y = rng.choice([0.0, ctx.stroke, rng.uniform(0, ctx.stroke)])
        x = np.array([rng.uniform(p.p0, p.p1), y, 0.0, 0.0, 0.0])
        for ev in range(len(EVENTS)):
            want = guard(ev, x, ctx)
            assert C.guard(ev, x, P, ctx.theta_grid, ctx.y_grid) == pytest.approx(want, rel=1e-12, abs=1e-12)
        assert C.initial_mode(x, P, ctx.theta_grid, ctx.y_grid) == initial_mode(x, ctx)


@pytest.mark.parametrize("law", ["curtain", "bore_limited"])
def test_area_curtain_twin(law):
    p = ServoParams(d2="0.5 mm", nozzle_area=law)
    P = C.pack_params(p)
    for x1 in np.concatenate([[-1e-6, 0.0], np.geomspace(1e-8, 1e-2, 40)]):
        assert C.area_curtain(x1, P) == pytest.approx(float(area_curtain(x1, p)), rel=REL, abs=1e-30)
        for p2 in (1.1e5, 1.6e5):
            assert C.q_out(p2, x1, P) == pytest.approx(float(q_out(p2, x1, p)), rel=REL, abs=1e-20)
    assert C.static_pressure(2e-4, P) == pytest.approx(float(static_pressure(2e-4, p)), rel=1e-12)


OPTIONS = {
    "held-paper": ServoParams(load_model="held_at_target"),
    "held-physical": ServoParams.preset("physical", load_model="held_at_target"),
    "adiabatic": ServoParams(chamber="adiabatic"),
    "bore-small-d2": ServoParams(d1="0.5 mm", d2="0.7 mm", nozzle_area="bore_limited"),
}


@pytest.mark.parametrize("p", list(OPTIONS.values()), ids=list(OPTIONS))
@pytest.mark.parametrize("sc", [SCENARIOS[0], SCENARIOS[2], SCENARIOS[4]], ids=lambda s: s.kind)
def test_option_twins(p, sc):
    """The options' twins (the load in force, the chamber) on the rhs, the series and the guards."""
    from model.aero import piston_load
    from model.hybrid import EVENTS
    from model.system import guard, series_compiled, series_of

    ctx, P, times, values = _P(p, sc)
    rng = np.random.default_rng(5)
    out = np.empty(5)
    for th in np.linspace(0, math.pi / 2, 13):
        want = float(piston_load(th, p, sc.target))
        assert C.piston_load(th, P) == pytest.approx(want, rel=REL, abs=1e-12)
        assert C.drive_force(1.5e5, 0.01, th, P) == pytest.approx(
            float(drive_force(1.5e5, 0.01, th, p, sc.target)), rel=1e-9
        )
    for _ in range(30):
        x = np.array([rng.uniform(p.p0, p.p1), rng.uniform(0, ctx.stroke), rng.uniform(-0.2, 0.2), 0.0, 0.02])
        t = rng.uniform(0, 3)
        for mode in range(len(MODES)):
            C.rhs_into(t, x, mode, P, ctx.theta_grid, ctx.y_grid, ctx.iff_grid, times, values, out)
            np.testing.assert_allclose(out, rhs(t, x, ctx, mode), rtol=1e-9, atol=1e-12)
        for ev in range(len(EVENTS)):
            g = C.guard(ev, x, P, ctx.theta_grid, ctx.y_grid)
            assert g == pytest.approx(guard(ev, x, ctx), rel=1e-12, abs=1e-12)
    t = np.linspace(0, 3, 20)
    X = np.vstack([np.linspace(p.p0, p.p1, 20), np.linspace(0, ctx.stroke, 20), np.zeros((3, 20))])
    want, got = series_of(t, X, ctx), series_compiled(t, X, ctx)
    for name in want:
        np.testing.assert_allclose(got[name], want[name], rtol=1e-9, atol=1e-15, err_msg=name)


@pytest.mark.parametrize("name", ["held-paper", "adiabatic"])
def test_fast_path_matches_tight_reference_under_options(name):
    p = OPTIONS[name]
    sc = Scenario(kind="feedforward_step", target="80 deg", t_end=3.0)
    _assert_close(simulate(p, sc), _reference(p, sc, "Radau"))


@pytest.mark.parametrize(
    "p",
    [
        *PRESETS,
        ServoParams(d1="0.25 mm", d2="0.175 mm"),
        ServoParams(p1="300 kPa"),
        ServoParams(p1="150 kPa"),
    ],
)
def test_feedforward_twin(p):
    """The compiled feed-forward chain (gap of Q1 = Q2, then Eq. 1) against the reference, NaN
    where the reference has NaN (out of the valve's reach)."""
    from model.actuator import holding_pressure
    from model.system import feedforward_current

    th = np.linspace(0.0, p.theta_max, 401)
    want = feedforward_current(th, p)
    got = np.empty(th.size)
    C.feedforward_into(np.asarray(holding_pressure(th, p), dtype=float), C.pack_params(p), got)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
    np.testing.assert_allclose(got, want, rtol=REL, atol=1e-15)


def test_a_twin_divides_by_zero_as_numpy_does():
    """The compiled functions take numpy's error model (model._jit): Eq. 1 with no current
    dependence at all divides by zero and gives a current out of range (NaN), not an exception
    from inside compiled code."""
    P = C.pack_params(ServoParams()).copy()
    P[C.I_TMA] = P[C.I_TMB] = 0.0
    assert math.isnan(C.current_for_gap(1e-4, P))


_VALUES = st.one_of(
    st.floats(-1e3, 1e3, allow_nan=False),
    st.sampled_from([0.0, -0.0, 1e-300, math.inf, -math.inf, math.nan]),
)


@given(
    x0=st.floats(-10.0, 10.0),
    width=st.floats(1e-12, 10.0),
    f0=_VALUES,
    f1=_VALUES,
    s=st.one_of(st.floats(-0.5, 1.5), st.sampled_from([0.0, 1.0])),
)
def test_np_interp2_is_numpys_interpolation_to_the_bit(x0, width, f0, f1, s):
    """The twin that serves numpy's numbers on the compiled path (the feed-forward at a target):
    ``np.interp`` over two points, to the bit, at the nodes, beyond the ends and with values
    that are infinite or NaN."""
    x1 = x0 + width
    x = x0 + s * (x1 - x0) if s not in (0.0, 1.0) else (x0 if s == 0.0 else x1)
    want = float(np.interp(x, [x0, x1], [f0, f1]))
    got = C.np_interp2(x, x0, x1, f0, f1)
    assert (math.isnan(got) and math.isnan(want)) or got == want, (got, want)


@pytest.mark.parametrize("fast", [True, False], ids=["compiled", "reference"])
@pytest.mark.parametrize(
    "p", [*PRESETS, ServoParams(d1="0.6 mm"), ServoParams(p1="150 kPa"), ServoParams(T2="450 K")]
)
def test_the_feedforward_at_a_target_is_the_tables_value_there(p, fast):
    """A law with a target builds no 2001-point table: its feed-forward, from the two table
    points around the target, equals the table's interpolation bit for bit (clipped points
    included: the compiled twin, compiled.feedforward_at, then computes p2 at 0 mA itself), and
    its exact current equals the component chain's."""
    from model.system import FeedForward, _linkage_tables, _tables_of, feedforward_current

    theta_grid = _linkage_tables(p)[0]
    table = _tables_of(p, fast)[2]
    rng = np.random.default_rng(7)
    for target in [0.0, float(p.theta_max), *theta_grid[[1, 1000, 1999]], *rng.uniform(0, p.theta_max, 40)]:
        near, exact = FeedForward(p, fast).at_target(float(target))
        assert near == float(np.interp(target, theta_grid, table))
        built = FeedForward(p, fast)
        built.grid  # noqa: B018 (the table built first: its two points are read)
        b_near, b_exact = built.at_target(float(target))
        assert b_near == near and (b_exact == exact or (math.isnan(b_exact) and math.isnan(exact)))
        want = float(feedforward_current(target, p))
        assert (math.isnan(exact) and math.isnan(want)) or exact == pytest.approx(want, rel=REL)


def test_a_run_keeping_only_its_metrics_gives_the_same_metrics():
    """``simulate(..., series=False)``, as a study runs each case: the same metrics, and the
    series the metrics read equal those of the whole run."""
    from model.system import METRIC_READS

    for sc in (
        Scenario(kind="angle_step", target="80 deg", t_end=2.0),
        Scenario(kind="feedforward_step", target="50 deg", t_end=2.0),
        Scenario(
            kind="profile", profile={"of": "setpoint", "shape": "sine", "offset": 0.8, "amplitude": 0.2}
        ),
    ):
        whole, lean = simulate(ServoParams(), sc), simulate(ServoParams(), sc, series=False)
        assert lean.metrics == whole.metrics
        assert set(lean.series) == set(METRIC_READS)
        for k in METRIC_READS:
            np.testing.assert_array_equal(lean[k], whole[k])
