"""The paper's actuator test (its Fig. 10): p2 imposed by a profile, the actuator, linkage and
plate alone under the load (the ``actuator_test`` kind), against the statics and on both paths."""

import numpy as np
import pytest

from model import Scenario, ServoParams, simulate
from model.actuator import holding_pressure
from model.units import P_ATM

T_UP = 30.0  # s, ambient to 90 kPa gauge, and as long back down: slow against the plate
RAMP = {
    "of": "p2",
    "shape": "table",
    "times": [0.0, T_UP, 2 * T_UP],
    "values": ["0 kPa gauge", "90 kPa gauge", "0 kPa gauge"],
}


def _run(p, method="Rodas4", rtol=1e-6):
    solver = {"method": method, "rtol": rtol}
    sc = Scenario(kind="actuator_test", profile=RAMP, t_end=2 * T_UP, solver=solver)
    return simulate(p, sc, n_points=6001)


def _event_time(r, name):
    return next(e["t"] for e in r.events if e["event"] == name)


@pytest.fixture(scope="module")
def paper():
    return _run(ServoParams())


def test_p2_follows_the_profile_and_the_current_is_zero(paper):
    p2_want = np.interp(paper.t, RAMP["times"], [P_ATM, P_ATM + 90e3, P_ATM])
    # to the solver tolerance (atol 1 Pa): a step across a corner of the table costs a few Pa
    np.testing.assert_allclose(paper.series["p2"], p2_want, atol=5.0)
    assert np.all(paper.series["current"] == 0.0)


def test_the_plate_leaves_the_closed_stop_at_the_breakaway(paper):
    p = ServoParams()
    t_leave = _event_time(paper, "leaves closed stop")
    p2_leave = np.interp(t_leave, paper.t, paper.series["p2"])
    assert p2_leave == pytest.approx(p.breakaway_pressure, abs=5.0)  # Pa
    assert (p2_leave - p.p0) / 1e3 == pytest.approx(26.0, abs=0.1)  # preload, F(0) and Fc over A1


def test_the_plate_follows_the_holding_curve_within_the_friction_band(paper):
    p = ServoParams()
    band = p.Fc / p.A1
    th, p2 = paper.series["theta"], paper.series["p2"]
    t_open = _event_time(paper, "open stop")
    grid = np.linspace(0.0, p.theta_max, 9001)
    ph = holding_pressure(grid, p)
    th_peak = grid[np.argmax(ph)]
    assert np.rad2deg(th_peak) == pytest.approx(67.0, abs=1.5)  # the holding pressure's peak
    # up to the peak (where the plate starts to run away), it follows the rising branch
    up = (paper.t < t_open) & (th > np.deg2rad(1.0)) & (th < th_peak - np.deg2rad(2.0))
    assert np.count_nonzero(up) > 100
    off = p2[up] - holding_pressure(th[up], p)
    assert np.all(np.abs(off) <= band)
    assert np.all(off >= 0.0)  # opening: the pressure leads the holding curve, friction opposes
    # the snap: past the peak the plate runs to the open stop once p2 passes the peak (plus the
    # friction)
    p2_open = np.interp(t_open, paper.t, p2)
    assert ph.max() <= p2_open <= ph.max() + band + 500.0
    # back down: the plate stays on the open stop until p2 falls below its holding pressure less
    # the friction, runs down past the peak and follows the rising branch from the other side
    t_back = _event_time(paper, "leaves open stop")
    p2_back = np.interp(t_back, paper.t, p2)
    assert p2_back == pytest.approx(float(holding_pressure(p.theta_max, p)) - band, abs=5.0)
    # (the drop from the open stop overshoots the rising branch and rebounds within a second)
    down = (paper.t > t_back + 1.5) & (th > np.deg2rad(1.0))
    off = p2[down] - holding_pressure(th[down], p)
    assert np.count_nonzero(down) > 100
    assert np.all(np.abs(off) <= band) and np.all(off <= 0.0)


def test_both_paths_agree_on_the_actuator_test(paper):
    ref = _run(ServoParams(), "LSODA", rtol=1e-10)  # the tight reference of the accuracy tests
    np.testing.assert_allclose(paper.series["p2"], ref.series["p2"], atol=50.0)  # 0.05 kPa
    # off the snaps and the first 0.1 s after an event: a p2 off by the solver tolerance (a few
    # Pa after the table's corner) moves an event by a millisecond, when the plate accelerates
    calm = np.abs(np.gradient(np.rad2deg(ref.series["theta"]), ref.t)) < 100.0
    for e in ref.events:
        calm &= ~((ref.t >= e["t"]) & (ref.t < e["t"] + 0.1))
    np.testing.assert_allclose(
        np.rad2deg(paper.series["theta"][calm]), np.rad2deg(ref.series["theta"][calm]), atol=0.02
    )
    for a, b in zip(paper.events, ref.events, strict=True):
        assert a["event"] == b["event"] and a["t"] == pytest.approx(b["t"], abs=5e-3)  # 15 Pa of p2


def test_a_p2_profile_belongs_to_the_actuator_test():
    with pytest.raises(ValueError, match="profile of p2"):
        Scenario(kind="actuator_test", profile={"of": "current", "start": 0.0, "end": 0.01})
    with pytest.raises(ValueError, match="takes a profile of"):
        Scenario(kind="profile", profile=RAMP)
    with pytest.raises(ValueError, match="outside the allowed range"):
        Scenario(kind="actuator_test", profile={**RAMP, "values": ["0 kPa gauge", "2 MPa", "0 kPa gauge"]})
    with pytest.raises(ValueError, match="continuous"):
        Scenario(
            kind="actuator_test",
            profile={"of": "p2", "start": "0 kPa gauge", "end": "60 kPa gauge", "duration": 0},
        )


@pytest.mark.parametrize("shape", ["ramp", "sine"])
def test_p2_ramp_and_sine_profiles_on_both_paths(shape):
    prof = {"of": "p2", "shape": shape, "start": "0 kPa gauge", "end": "50 kPa gauge", "duration": 5.0}
    if shape == "sine":
        prof = {"of": "p2", "shape": "sine", "offset": "40 kPa gauge", "amplitude": 10e3, "frequency": 0.2}
    runs = [
        simulate(ServoParams(), Scenario(kind="actuator_test", profile=prof, t_end=6.0, solver={"method": m}))
        for m in ("Rodas4", "LSODA")
    ]
    want = np.interp(runs[0].t, [0, 5], [P_ATM, P_ATM + 50e3]) if shape == "ramp" else None
    if want is None:
        want = P_ATM + 40e3 + 10e3 * np.sin(2 * np.pi * 0.2 * runs[0].t)
    for r in runs:
        np.testing.assert_allclose(r.series["p2"], want, atol=2.0)
    np.testing.assert_allclose(runs[0].series["theta"], runs[1].series["theta"], atol=np.deg2rad(0.02))
