"""A friction that sticks (``friction = "stick_slip"``, the physical preset's): the hybrid stuck
mode holds the plate mid-stroke, on both paths, and the p2 ramp of the actuator test shows the
hysteresis of the static friction."""

import numpy as np
import pytest

from model import Scenario, ServoParams, simulate
from model.actuator import holding_pressure
from model.hybrid import EVENTS, MODES, STUCK
from model.linearize import linearize
from model.params import DEG

ALT_LINKAGE = {"b0": -26.0 * DEG, "g0": 30.2 * DEG}  # the report's alternative linkage (it crept)
RAMP = {
    "of": "p2",
    "shape": "table",
    "times": [0.0, 30.0, 60.0],
    "values": ["0 kPa gauge", "90 kPa gauge", "0 kPa gauge"],
}


def _sticking(**kw):
    return ServoParams.with_values(ServoParams.preset("physical"), **kw)


def test_the_physical_preset_sticks_and_the_paper_preset_does_not():
    assert ServoParams.preset("physical").friction == "stick_slip"
    assert ServoParams().friction == "smooth"
    assert MODES[STUCK].sticking and not MODES[STUCK].moves
    assert {e.name for e in EVENTS if e.mode == STUCK} == {"slips"}


@pytest.mark.parametrize("method", ["Rodas4", "LSODA"])
@pytest.mark.parametrize("base", ["paper_alt", "physical_alt"])
def test_the_alternative_linkage_holds_still(method, base):
    """The report's alternative linkage crept from 73.9 to 79.9 deg over 30 s under the smooth
    law (a 1650 N s/m damper at rest): with the friction that sticks it stops and stays."""
    if base == "paper_alt":
        p = ServoParams.with_values(ServoParams(), friction="stick_slip", v_smooth=5e-4, **ALT_LINKAGE)
    else:
        p = _sticking(**ALT_LINKAGE)
    sc = Scenario(kind="feedforward_step", target="80 deg", t_end=30.0, solver={"method": method})
    r = simulate(p, sc, n_points=3001)
    th = r.series["theta"]
    last = r.t >= 25.0
    assert r.events[-1]["event"] == "sticks"
    assert 1 * DEG < th[-1] < p.theta_max - 1 * DEG  # mid-travel
    assert np.ptp(th[last]) <= 1e-9
    assert np.all(r.series["v"][last] == 0.0)


def test_the_smooth_law_still_creeps():
    p = ServoParams.with_values(ServoParams(), **ALT_LINKAGE)
    r = simulate(p, Scenario(kind="feedforward_step", target="80 deg", t_end=30.0), n_points=3001)
    assert np.ptp(r.series["theta"][r.t >= 25.0]) > 1e-3  # its creep, kept for the paper preset


@pytest.fixture(scope="module")
def ramps():
    p = ServoParams.preset("physical")
    runs = []
    for method, rtol in (("Rodas4", 1e-6), ("LSODA", 1e-10)):  # the fast path, the tight reference
        solver = {"method": method, "rtol": rtol}
        runs.append(
            simulate(
                p, Scenario(kind="actuator_test", profile=RAMP, t_end=60.0, solver=solver), n_points=6001
            )
        )
    return p, runs


def test_the_p2_ramp_shows_the_hysteresis_of_the_static_friction(ramps):
    p, (r, _) = ramps
    fs = p.Fs / p.A1
    th, p2 = r.series["theta"], r.series["p2"]
    off = p2 - holding_pressure(th, p)  # = F_net / A1: p2 is imposed
    t_open = next(e["t"] for e in r.events if e["event"] == "open stop")
    t_back = next(e["t"] for e in r.events if e["event"] == "leaves open stop")
    mid = (th > 5 * DEG) & (th < 60 * DEG)
    up, down = mid & (r.t < t_open), mid & (r.t > t_back + 1.5)
    assert np.count_nonzero(up) > 100 and np.count_nonzero(down) > 100
    # opening, the pressure leads the holding curve; closing, it lags: never by more than Fs/A1 (and the
    # few Pa p2 gains in the first samples of a slip)
    assert np.all((off[up] > 0) & (off[up] <= fs * 1.01))
    assert np.all((off[down] < 0) & (off[down] >= -fs * 1.01))
    # the plate slips where |F_net| reaches Fs: the curves up and down lie 2 Fs/A1 apart there
    assert off[up].max() - off[down].min() == pytest.approx(2 * fs, rel=0.01)
    # and at one pressure the openings differ
    p_mid = p.p0 + 45e3
    th_up = np.interp(p_mid, p2[up], th[up])
    th_down = np.interp(p_mid, p2[down][::-1], th[down][::-1])
    assert th_down - th_up > 3 * DEG
    # stuck between the slips: theta is constant there
    stuck = [e for e in r.events if e["event"] in ("sticks", "slips")]
    assert len(stuck) > 20


def test_slips_at_the_static_friction(ramps):
    p, (r, _) = ramps
    for e in r.events:
        if e["event"] != "slips":
            continue
        k = np.searchsorted(r.t, e["t"])
        th = r.series["theta"][k - 1]  # stuck until the slip
        p2 = np.interp(e["t"], r.t, r.series["p2"])
        assert abs(p2 - float(holding_pressure(th, p))) * p.A1 == pytest.approx(p.Fs, rel=2e-3), k


def test_both_paths_agree_on_the_sticking_ramp(ramps):
    _p, (r, ref) = ramps
    assert [e["event"] for e in r.events] == [e["event"] for e in ref.events]
    np.testing.assert_allclose(r.series["p2"], ref.series["p2"], atol=50.0)
    for a, b in zip(r.events, ref.events, strict=True):
        assert a["t"] == pytest.approx(b["t"], abs=5e-3)  # 15 Pa of p2
    # where the plate rests on either path (away from a slip on both): the same place
    calm = np.ones(r.t.shape, dtype=bool)
    for e in (*r.events, *ref.events):
        calm &= np.abs(r.t - e["t"]) > 0.05
    np.testing.assert_allclose(
        np.rad2deg(r.series["theta"][calm]), np.rad2deg(ref.series["theta"][calm]), atol=0.02
    )


def test_the_linearisation_takes_the_sliding_branch():
    """A sticking friction has no derivative at rest: linearize uses the sliding law (the
    smoothed Coulomb-Stribeck force, as the smooth and Stribeck laws)."""
    p = ServoParams.preset("physical")
    lin = linearize(p, 60 * DEG)
    lin_stribeck = linearize(ServoParams.with_values(p, friction="stribeck"), 60 * DEG)
    np.testing.assert_allclose(lin.A, lin_stribeck.A, rtol=1e-12)
