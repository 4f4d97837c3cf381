"""The whole system: end stops, steady state against the static solve, conservation, Eq. 8."""

import math
import subprocess
import sys

import numpy as np
import pytest

from model import ModelError, Scenario, ServoParams, iter_simulation, simulate
from model.actuator import static_opening
from model.flow import static_pressure, valve_linearisation
from model.torque_motor import gap

P = ServoParams()


def test_model_imports_neither_fastapi_nor_viser():
    code = (
        "import sys, model, model.static, model.linearize, model.sweeps; "
        "bad = [m for m in ('fastapi', 'viser', 'server', 'uvicorn') if m in sys.modules]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_closed_stop_holds_below_breakaway():
    # a supply too weak to reach the breakaway pressure: the piston never leaves its stop
    p = ServoParams(p1="120 kPa")
    r = simulate(p, Scenario(kind="current_step", current="100 mA", t_end=2.0))
    assert np.all(r["y"] == 0.0) and np.all(r["v"] == 0.0)
    assert r["p2"][-1] < p.breakaway_pressure


def test_open_stop_holds():
    # 100 mA gives ~87 kPa gauge, beyond the peak holding pressure: the plate runs to 90 deg and stays
    r = simulate(P, Scenario(kind="current_step", current="100 mA", t_end=3.0))
    assert r["y"].max() <= P.stroke_eff
    assert r["theta"][-1] == pytest.approx(math.pi / 2)
    hit = [e["t"] for e in r.events if e["event"] == "open stop"]
    assert hit, r.events
    after = r.t > hit[0] + 0.01
    assert np.all(r["y"][after] == pytest.approx(P.stroke_eff)) and np.all(r["v"][after] == 0.0)


@pytest.mark.parametrize("i_ma", [5.0, 12.0, 20.0])
def test_steady_state_meets_static_solve(i_ma):
    r = simulate(P, Scenario(kind="current_step", current=f"{i_ma} mA", t_end=6.0))
    p2_static = static_pressure(gap(i_ma * 1e-3, P), P)
    assert r["p2"][-1] == pytest.approx(p2_static, rel=1e-5)
    # the plate stops within the friction band around the static opening
    th_lo = static_opening(p2_static - P.Fc / P.A1, P)
    th_hi = static_opening(p2_static + P.Fc / P.A1, P)
    assert th_lo - 1e-3 <= r["theta"][-1] <= th_hi + 1e-3
    assert abs(r["v"][-1]) < 1e-3


def test_mass_conservation_in_the_chamber():
    """Isothermal fixed volume: p2(t) - p2(0) = R T2 / V * integral of (Q1 - Q2)."""
    r = simulate(P, Scenario(t_end=1.0), n_points=20001)
    net = r["Q1"] - r["Q2"]
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (net[1:] + net[:-1]) * np.diff(r.t))])
    predicted = r["p2"][0] + P.R * P.T2 / P.V * integral
    assert np.max(np.abs(predicted - r["p2"])) < 20.0  # Pa, out of a 62 kPa change


def test_polytropic_chamber_conserves_mass():
    """Growing volume: the gas mass p2 V(y)^(1/n)... checked through the energy-free form:
    d(p2 V^n)/dt = n R T2 V^(n-1) (Q1 - Q2)."""
    p = ServoParams.preset("physical")
    r = simulate(p, Scenario(t_end=2.0), n_points=20001)
    vol = p.V + p.A1 * r["y"]
    lhs = r["p2"] * vol**p.n_poly
    rate = p.n_poly * p.R * p.T2 * vol ** (p.n_poly - 1) * (r["Q1"] - r["Q2"])
    integral = np.concatenate([[0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(r.t))])
    assert np.max(np.abs(lhs[0] + integral - lhs)) / lhs[-1] < 2e-3


def test_eq8_time_constant_matches_small_signal_response():
    i0 = 10e-3
    sc = Scenario(
        kind="current_step",
        start="equilibrium",
        initial_current=i0,
        current=i0 + 0.2e-3,
        t_step=0.2,
        t_end=2.0,
    )
    r = simulate(P, sc, n_points=8001)
    tau = valve_linearisation(float(gap(i0, P)), P)["tau"]
    assert r.metrics["p2"].t63 == pytest.approx(tau, rel=0.03)


def test_equilibrium_start_stays_put():
    sc = Scenario(
        kind="current_step", start="equilibrium", initial_current="10 mA", current="10 mA", t_end=1.0
    )
    r = simulate(P, sc)
    assert np.ptp(r["p2"]) < 1.0 and np.ptp(r["theta"]) < 1e-6


def test_streamed_chunks_equal_simulate():
    sc = Scenario(kind="angle_step", target="75 deg", t_end=2.0)
    run = iter_simulation(P, sc, n_points=333)
    chunks = list(run)
    assert len(chunks) > 1
    r = simulate(P, sc, n_points=333)
    for k in ("t", "p2", "theta", "current"):
        assert np.array_equal(np.concatenate([c[k] for c in chunks]), r[k])


def test_series_units_and_names():
    r = simulate(P, Scenario(t_end=0.2))
    assert set(r.series) == {"p2", "Q1", "Q2", "gap", "current", "y", "v", "theta", "F", "M", "setpoint"}
    assert r.units["p2"] == "Pa" and r.display_units["p2"] == "kPa gauge"
    assert set(r.metrics) == {"p2", "y", "theta"}
    d = r.to_dict()
    assert set(d) >= {"params", "scenario", "units", "series", "metrics"}


def test_profiles_run():
    ramp = Scenario(
        kind="profile",
        t_end=2.0,
        profile={
            "of": "setpoint",
            "shape": "ramp",
            "start": "45 deg",
            "end": "75 deg",
            "t0": 0.5,
            "duration": 1.0,
        },
    )
    r = simulate(P, ramp)
    assert math.degrees(r["setpoint"][-1]) == pytest.approx(75)
    assert math.degrees(r["theta"][-1]) == pytest.approx(75, abs=1.0)
    sine = Scenario(
        kind="profile",
        t_end=1.0,
        profile={"of": "current", "shape": "sine", "offset": "20 mA", "amplitude": "5 mA", "frequency": 2.0},
    )
    r = simulate(P, sine)
    assert r["current"].max() == pytest.approx(0.025, abs=2e-4)
    table = Scenario(
        kind="profile",
        t_end=1.0,
        profile={
            "of": "current",
            "shape": "table",
            "times": [0, 0.5, 1.0],
            "values": ["0 mA", "30 mA", "30 mA"],
        },
    )
    r = simulate(P, table)
    assert r["current"][-1] == pytest.approx(0.03)


def test_unreachable_target_is_a_clear_error():
    with pytest.raises(ModelError, match=r"target = 30 deg cannot be held within 0 \.\. 100 mA"):
        simulate(P, Scenario(kind="angle_step", target="30 deg"))


def test_wall_time_budget():
    sc = Scenario(t_end=3.0, solver={"method": "RK45", "max_wall_time": 0.01, "rtol": 1e-10})
    with pytest.raises(ModelError, match="wall-time budget"):
        simulate(P, sc)


def test_armature_lag_delays_the_current():
    p = ServoParams(tau_tm="20 ms")
    r = simulate(p, Scenario(kind="current_step", current="30 mA", t_end=0.5), n_points=5001)
    k = np.searchsorted(r.t, 0.02)
    assert r["current"][k] == pytest.approx(0.03 * (1 - math.exp(-1)), rel=0.02)


def test_a_derived_series_needs_no_twin(monkeypatch):
    """A series computed from the others (model.results.DERIVED) comes out of both paths."""
    from model import results

    monkeypatch.setitem(results.SERIES, "Qnet", ("kg/s", "g/s", "net mass flow into the chamber"))
    monkeypatch.setitem(results.DERIVED, "Qnet", lambda s, p: s["Q1"] - s["Q2"])
    for method in ("Rodas4", "LSODA"):
        r = simulate(ServoParams(), Scenario(kind="angle_step", t_end=0.3, solver={"method": method}))
        np.testing.assert_array_equal(r["Qnet"], r["Q1"] - r["Q2"])
        assert r.to_dict(["Qnet"])["units"]["Qnet"] == "kg/s"


def test_the_runs_that_never_settled_say_so():
    """The audit's two cases: a limit cycle at V = 125 mL under the closed loop, and d1 = 0.5 mm
    (n held) still creeping at 3 s. Neither reports a settling time; each names its reason."""
    from model.sweeps import apply_case

    r = simulate(ServoParams.with_values(ServoParams(), V="125 mL"), Scenario(kind="angle_step", t_end=5.0))
    m = r.metrics["theta"]
    assert not m.settled and m.reason == "limit_cycle" and m.settling_time_2pct is None
    assert math.degrees(m.detail["min"]) < 45 and math.degrees(m.detail["max"]) == pytest.approx(90, abs=0.1)
    assert m.detail["period"] > 0
    slow = apply_case(ServoParams(), {"d1": 0.5e-3}, ["n"])
    r = simulate(slow, Scenario(kind="feedforward_step", t_end=3.0))
    m = r.metrics["theta"]
    assert not m.settled and m.reason == "still_moving" and m.detail["rate"] > 0
    assert m.settling_time_2pct is None and m.t63 is not None  # stepinfo's values stay
    base = simulate(ServoParams(), Scenario(kind="feedforward_step", t_end=3.0))
    assert base.metrics["p2"].settled and base.metrics["p2"].settling_time_2pct == pytest.approx(
        0.632, abs=0.002
    )


@pytest.mark.parametrize("load_model", ["angle_dependent", "held_at_target"])
def test_breakaway_under_either_load_model(load_model):
    """The piston leaves its closed stop at (p0 A01 + preload + F + Fc) / A1: F = F(0) with the
    angle-dependent load (26.0 kPa gauge), F(target) = 35.2 N held (37.8 kPa gauge)."""
    from model.aero import load_force

    p = ServoParams(load_model=load_model)
    r = simulate(p, Scenario(t_end=1.0), n_points=20001)
    t_leave = r.events[0]["t"]
    assert r.events[0]["event"] == "leaves closed stop"
    f = load_force(math.radians(80) if load_model == "held_at_target" else 0.0, p)
    want = (p.p0 * p.A01 + p.preload + float(f) + p.Fc) / p.A1
    assert np.interp(t_leave, r.t, r.series["p2"]) == pytest.approx(want, abs=5.0)
    assert (want - p.p0) / 1e3 == pytest.approx(26.0 if load_model == "angle_dependent" else 37.76, abs=0.01)


def test_adiabatic_chamber_is_k_times_the_isothermal_one():
    from model.system import FREE, make_context, rhs

    iso, adi = ServoParams(), ServoParams(chamber="adiabatic")
    sc = Scenario(kind="current_step", current="20 mA")
    c_iso, c_adi = make_context(iso, sc), make_context(adi, sc)
    rng = np.random.default_rng(7)
    for _ in range(20):
        x = np.array([rng.uniform(iso.p0, iso.p1), rng.uniform(0, 0.04), rng.uniform(-0.1, 0.1), 0.0, 0.02])
        d_iso, d_adi = rhs(0.5, x, c_iso, FREE), rhs(0.5, x, c_adi, FREE)
        assert d_adi[0] == pytest.approx(iso.k * d_iso[0], rel=1e-12)
        np.testing.assert_array_equal(d_adi[1:], d_iso[1:])


def test_adiabatic_chamber_settles_k_times_faster():
    t_iso = simulate(ServoParams()).metrics["p2"].settling_time_2pct
    t_adi = simulate(ServoParams(chamber="adiabatic")).metrics["p2"].settling_time_2pct
    assert t_adi == pytest.approx(t_iso / 1.4, rel=2e-3)
    assert t_adi == pytest.approx(0.632 / 1.4, rel=0.01)


def test_eq8_and_linearize_under_the_options():
    from model.linearize import linearize
    from model.linkage import y_of_theta

    th = math.radians(80)
    base = linearize(P, th)
    adi = linearize(ServoParams(chamber="adiabatic"), th)
    assert adi.eq8["tau"] == pytest.approx(base.eq8["tau"] / P.k, rel=1e-12)
    phys = ServoParams.preset("physical")
    lp = linearize(phys, th)
    grown = phys.V + phys.A1 * float(y_of_theta(th, phys))
    assert lp.eq8["volume"] == pytest.approx(grown, rel=1e-12) and lp.eq8["exponent"] == phys.n_poly
    s = lp.eq8["dQ2_dp2"] - lp.eq8["dQ1_dp2"]
    assert lp.eq8["tau"] == pytest.approx(grown / (phys.n_poly * phys.R * phys.T2 * s), rel=1e-12)
    assert lp.eq8["tau"] > 3 * base.eq8["tau"]
    # held at the operating point: the load's slope leaves the stiffness, the plant pole past the
    # peak of the holding pressure (+1.97 1/s) becomes the spring's over the friction's damping
    held = linearize(ServoParams(load_model="held_at_target"), th)
    assert max(base.poles().real) > 1.5
    slow = max(held.poles().real)
    assert slow == pytest.approx(-P.ky / (P.Fc / P.v_smooth + P.By), rel=0.02)
    assert held.eq8["tau"] == base.eq8["tau"]  # Eq. 8 holds the piston: the load does not enter
