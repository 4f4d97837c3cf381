"""Validation against the paper's published figures (MODEL_SPEC.md), with stated tolerances.

Whole transients: this is the slower tier (``-m validation``).
"""

import itertools
import math

import numpy as np
import pytest

from model import Scenario, ServoParams, simulate
from model.actuator import holding_pressure
from model.flow import static_pressure
from model.static import n_family
from model.torque_motor import gap

pytestmark = pytest.mark.validation
P = ServoParams()
BASE = Scenario(kind="feedforward_step", target="80 deg", t_end=3.0)


@pytest.fixture(scope="module")
def baseline():
    return simulate(P, BASE)


def test_baseline_response_time_0632(baseline):
    """The paper's 0.632 s is the 2 % settling time of p2 (within 5 %)."""
    assert baseline.metrics["p2"].settling_time_2pct == pytest.approx(0.632, rel=0.05)
    # MODEL_SPEC's reference: t63 about 0.18 s
    assert baseline.metrics["p2"].t63 == pytest.approx(0.18, abs=0.02)


def test_feedforward_current_about_18ma(baseline):
    assert baseline["current"][-1] * 1e3 == pytest.approx(18.0, abs=0.5)
    assert (baseline["p2"][-1] - P.p0) == pytest.approx(62e3, abs=0.3e3)


def test_open_loop_step_ends_near_58_deg(baseline):
    """80 deg lies past the peak of the holding pressure: the open-loop plate stops near 58 deg."""
    assert math.degrees(baseline["theta"][-1]) == pytest.approx(58, abs=1.5)


def test_closed_loop_holds_80_deg():
    r = simulate(P, Scenario(kind="angle_step", target="80 deg", t_end=3.0))
    assert math.degrees(r["theta"][-1]) == pytest.approx(80, abs=0.1)
    # MODEL_SPEC: the PD loop with feed-forward reaches 80 deg in about 0.5 s (2 % band)
    assert r.metrics["theta"].settling_time_2pct == pytest.approx(0.5, abs=0.1)
    assert r["current"].max() <= P.i_max


def test_breakaway_26_kpa_gauge():
    assert (P.breakaway_pressure - P.p0) / 1e3 == pytest.approx(26.0, abs=0.5)
    # dynamically: the piston leaves its stop when p2 passes the breakaway pressure
    r = simulate(P, BASE, n_points=6001)
    k = np.nonzero(r["y"] > 0)[0][0]
    assert (r["p2"][k] - P.p0) / 1e3 == pytest.approx(26.0, abs=0.5)


def test_top_of_travel_is_pressure_sensitive():
    """Hot test: ~35 deg of travel while p2 went from 63 to 61 kPa gauge near the top.

    The model's holding pressure lies within 61..63 kPa gauge on two pieces, one per branch of the
    curve (56.5..60.8 deg rising, 76.3..82.4 deg falling, about 10 deg together) and is below
    61 kPa gauge above 82.4 deg; the report compares that with the paper's 35 deg."""
    th = np.radians(np.linspace(0, 90, 90001))
    ph = (holding_pressure(th, P) - P.p0) / 1e3
    k = int(np.argmax(ph))
    spans = []
    for sl in (slice(0, k + 1), slice(k, None)):
        band = np.degrees(th[sl][(ph[sl] >= 61.0) & (ph[sl] <= 63.0)])
        spans.append((band.min(), band.max()))
    (a0, a1), (b0, b1) = spans
    assert a0 == pytest.approx(56.5, abs=0.2) and a1 == pytest.approx(60.8, abs=0.2)
    assert b0 == pytest.approx(76.3, abs=0.2) and b1 == pytest.approx(82.4, abs=0.1)
    assert np.all(ph[th > np.radians(82.5)] < 61.0)


def test_holding_pressure_peak_and_80_deg():
    th = np.radians(np.linspace(0, 90, 9001))
    ph = (holding_pressure(th, P) - P.p0) / 1e3
    assert ph.max() == pytest.approx(64, abs=0.5)
    assert math.degrees(th[np.argmax(ph)]) == pytest.approx(67, abs=1.5)


def test_p2_at_zero_current_51_kpa():
    assert (static_pressure(gap(0.0, P), P) - P.p0) / 1e3 == pytest.approx(51, abs=1.0)


def test_n_family_trends():
    """A small n spreads p2 between its limits (wider range); a large n narrows it."""
    fam = n_family(P)
    spans = {}
    for n in (1.28, 0.94, 0.64, 0.48, 0.32):
        col = fam.columns[f"p2_n{n:g}"]
        spans[n] = col[0] - col[-1]  # p2 at a closed gap minus p2 at lc0
    ordered = [spans[n] for n in (1.28, 0.94, 0.64, 0.48, 0.32)]
    assert all(a < b for a, b in itertools.pairwise(ordered))


def _settle(params):
    return simulate(params, BASE).metrics["p2"].settling_time_2pct


def test_d1_sweep_larger_orifice_is_faster():
    times = []
    for d1 in (0.5e-3, 0.75e-3, 1.0e-3, 1.25e-3):
        q = ServoParams.with_values(P, d1=d1, d2=d1**2 / (4 * P.n * P.lc0))
        times.append(_settle(q))
    assert all(a > b for a, b in itertools.pairwise(times)), times


def test_v_sweep_smaller_volume_is_faster():
    times = [_settle(ServoParams(V=f"{v} mL")) for v in (25, 50, 100)]
    assert all(a < b for a, b in itertools.pairwise(times))
    # isothermal fixed volume: the settling time scales with V
    assert times[2] / times[0] == pytest.approx(4.0, rel=0.1)


def test_temperature_matters_little():
    times = [_settle(ServoParams(T2=f"{t} degC")) for t in (30, 230)]
    assert abs(times[0] - times[1]) / _settle(P) < 0.35


def test_physical_preset_is_several_times_slower():
    phys = simulate(ServoParams.preset("physical"), Scenario(kind="feedforward_step", t_end=8.0))
    paper = simulate(P, Scenario(kind="feedforward_step", t_end=8.0))
    # the physical preset's plate moves by stick-slip (its friction sticks): each slip pumps the
    # growing chamber, so its p2 ripples and does not settle; its opening settles, much later
    assert phys.metrics["p2"].settling_time_2pct is None
    assert phys.metrics["theta"].settling_time_2pct > 2.5 * paper.metrics["p2"].settling_time_2pct
