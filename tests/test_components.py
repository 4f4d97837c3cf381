"""Components: torque motor, orifice flow, flapper valve, linkage, load, actuator."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from model import ServoParams
from model.actuator import friction_force, holding_pressure, static_opening
from model.aero import load_force, load_torque
from model.flow import (
    area_curtain,
    critical_ratio,
    flow_function,
    gap_for_pressure,
    orifice_flow,
    q_in,
    q_out,
    static_pressure,
    valve_linearisation,
)
from model.linkage import check_assembly, dy_dtheta, joints, rod_angle, theta_of_y, y_of_theta
from model.torque_motor import baffle_displacement, current_for_gap, gap

P = ServoParams()
pressures = st.floats(20e3, 2e6)
ratios = st.floats(0.0, 1.0)


# --- torque motor, Eq. 1 --------------------------------------------------------------------------
def test_torque_motor_fit_in_paper_units():
    # xc = a0 i^2 + b0 i + c0 in mm with i in mA
    for i_ma in (0.0, 18.0, 50.0, 100.0):
        xc_mm = -2.424e-6 * i_ma**2 + 0.001166 * i_ma + 0.001818
        assert baffle_displacement(i_ma * 1e-3, P) * 1e3 == pytest.approx(xc_mm, rel=1e-12)
    assert gap(0.0, P) == pytest.approx(0.0932e-3, abs=0.05e-6)
    assert 0 < gap(0.1, P) < 1e-6  # the gap nearly closes at 100 mA


@given(st.floats(0.0, 0.1))
def test_current_for_gap_inverts(i):
    assert current_for_gap(gap(i, P), P) == pytest.approx(i, abs=1e-9)


# --- flow, Eqs. 2-3 --------------------------------------------------------------------------------
def test_critical_ratio_of_air():
    assert critical_ratio(1.4) == pytest.approx(0.5283, abs=1e-4)


@given(st.floats(1.05, 1.67), st.floats(0.0, 1.0))
def test_flow_function_choked_below_critical(k, r):
    rc = critical_ratio(k)
    if r <= rc:
        assert flow_function(r, k) == pytest.approx(flow_function(rc, k))


@given(st.floats(1.05, 1.67))
def test_subsonic_and_choked_join_continuously(k):
    rc = critical_ratio(k)
    eps = 1e-9
    assert flow_function(rc - eps, k) == pytest.approx(flow_function(rc + eps, k), rel=1e-6)
    # the choked value is the maximum of the subsonic curve
    r = np.linspace(rc, 1.0, 2001)
    assert np.all(flow_function(r, k) <= flow_function(rc, k) + 1e-12)


@given(st.floats(1.05, 1.67))
def test_flow_function_continuous_at_laminar_end(k):
    assert flow_function(0.999 - 1e-10, k) == pytest.approx(flow_function(0.999 + 1e-10, k), rel=1e-5)
    assert flow_function(1.0, k) == 0.0


@given(pressures, pressures)
def test_flow_follows_sign_of_pressure_difference(pa, pb):
    q = orifice_flow(1e-6, 0.6, pa, 400.0, pb, 400.0, 1.4, 287.0)
    assert np.isfinite(q)
    assert np.sign(q) == np.sign(pa - pb) or (q == 0 and pa == pb)
    # reversing the sides reverses the flow
    assert orifice_flow(1e-6, 0.6, pb, 400.0, pa, 400.0, 1.4, 287.0) == pytest.approx(-q)


@given(st.floats(101.4e3, 188e3), st.floats(0.0, 0.09e-3), st.floats(1e-8, 0.05e-3))
def test_nozzle_flow_grows_with_gap(p2, x1, dx):
    assert q_out(p2, x1 + dx, P) >= q_out(p2, x1, P)


def test_finite_at_equal_pressures_and_zero_gap():
    assert q_out(P.p0, 0.05e-3, P) == 0.0
    assert q_out(150e3, 0.0, P) == 0.0
    assert q_in(P.p1, P) == 0.0
    for f in (q_in(P.p0, P), q_out(P.p0 * (1 + 1e-12), 0.05e-3, P)):
        assert np.isfinite(f)


def test_curtain_law_is_eq3_uncapped():
    small = ServoParams(d2="0.175 mm")  # the paper's d1 = 0.25 mm case, n held: gap > d2/4
    assert small.nozzle_area == "curtain"
    assert area_curtain(0.09e-3, small) == pytest.approx(math.pi * small.d2 * 0.09e-3, rel=1e-15)
    assert area_curtain(0.01e-3, P) == pytest.approx(math.pi * P.d2 * 0.01e-3, rel=1e-15)
    assert area_curtain(-1e-6, P) == 0.0


@pytest.mark.parametrize("d2", ["0.175 mm", "2.8 mm", "8 mm"])
def test_series_law_joins_curtain_at_small_gaps_and_bore_at_large(d2):
    q = ServoParams(d2=d2, nozzle_area="bore_limited")
    ab = math.pi * q.d2**2 / 4
    for x1 in np.geomspace(1e-4, 1e-2, 9) * q.d2 / 4:  # x1 < d2/40: within 0.5 % of the curtain
        ac = math.pi * q.d2 * x1
        assert float(area_curtain(x1, q)) == pytest.approx(ac, rel=5e-3)
    for x1 in np.geomspace(2.5, 100, 9) * q.d2:  # x1 > 2.5 d2: within 0.5 % of the bore
        assert float(area_curtain(x1, q)) == pytest.approx(ab, rel=5e-3)
    x1 = np.linspace(0, 3 * q.d2, 301)
    a = np.asarray(area_curtain(x1, q))
    assert np.all(np.diff(a) > 0) and np.all(a <= np.minimum(math.pi * q.d2 * x1, ab) + 1e-30)
    assert area_curtain(q.d2 / 4, q) == pytest.approx(ab / math.sqrt(2), rel=1e-12)
    assert area_curtain(0.0, q) == 0.0


def test_gap_for_pressure_inverts_either_law():
    for q in (ServoParams(d2="0.5 mm"), ServoParams(d2="0.5 mm", nozzle_area="bore_limited")):
        x1 = np.linspace(2e-6, 0.2e-3, 60)
        p2 = static_pressure(x1, q)
        assert gap_for_pressure(p2, q) == pytest.approx(x1, rel=1e-6)
    q = ServoParams(d2="0.5 mm", nozzle_area="bore_limited")
    p_open = static_pressure(1.0, q)  # the bore fully open: no gap gives a lower p2
    assert math.isnan(gap_for_pressure(p_open - 100.0, q))


# --- static flapper valve ------------------------------------------------------------------------------
@given(st.floats(0.0, 0.095e-3))
def test_static_pressure_balances_flows(x1):
    p2 = static_pressure(x1, P)
    assert P.p0 <= p2 <= P.p1
    assert q_in(p2, P) == pytest.approx(q_out(p2, x1, P), rel=1e-6, abs=1e-12)


def test_static_pressure_monotonic_in_gap_and_inverse():
    x1 = np.linspace(1e-6, P.lc0, 200)
    p2 = static_pressure(x1, P)
    assert np.all(np.diff(p2) < 0)
    assert gap_for_pressure(p2, P) == pytest.approx(x1, rel=1e-6)
    assert static_pressure(0.0, P) == pytest.approx(P.p1)


def test_eq8_time_constant_and_gain():
    lin = valve_linearisation(gap_for_pressure(P.p0 + 62e3, P), P)
    # MODEL_SPEC: the Eq. 8 time constant at 80 deg is about 0.15 s
    assert lin["tau"] == pytest.approx(0.15, abs=0.01)
    assert lin["gain"] < 0  # a wider gap lowers p2
    assert lin["dQ1_dp2"] < 0 < lin["dQ2_dp2"]


# --- linkage, Eq. 10 ----------------------------------------------------------------------------------
def test_linkage_basics():
    assert y_of_theta(0.0, P) == pytest.approx(0.0, abs=1e-15)
    assert y_of_theta(math.pi / 2, P) == pytest.approx(50.2e-3, abs=0.1e-3)
    check_assembly(P)
    assert np.rad2deg(rod_angle(np.linspace(0, math.pi / 2, 91), P)).max() < 58.6


@given(st.floats(0.0, math.pi / 2))
def test_linkage_inverse_round_trips(theta):
    assert theta_of_y(y_of_theta(theta, P), P) == pytest.approx(theta, abs=1e-9)


@given(st.floats(0.01, math.pi / 2 - 0.01))
def test_transmission_ratio_is_the_derivative(theta):
    h = 1e-6
    fd = (y_of_theta(theta + h, P) - y_of_theta(theta - h, P)) / (2 * h)
    assert dy_dtheta(theta, P) == pytest.approx(fd, rel=1e-6)


@given(st.floats(0.0, math.pi / 2))
def test_joints_keep_link_lengths(theta):
    j = joints(theta, P)
    assert np.linalg.norm(j["crank_pin"] - j["shaft"]) == pytest.approx(P.l2)
    assert np.linalg.norm(j["piston_pin"] - j["crank_pin"]) == pytest.approx(P.l1)
    # the piston pin stays on the stroke axis and has moved by the stroke
    assert j["piston_pin"][1] == pytest.approx(j["piston_pin_closed"][1])
    assert j["piston_pin_closed"][0] - j["piston_pin"][0] == pytest.approx(y_of_theta(theta, P))


def test_linkage_that_cannot_assemble_is_refused():
    with pytest.raises(ValueError, match=r"cannot assemble|locks"):
        check_assembly(ServoParams(l1="20 mm", l2="25 mm"))


# --- load, Eqs. 11-12 -----------------------------------------------------------------------------------
def test_load_fit_values():
    assert load_force(math.radians(80), P) == pytest.approx(35.2, abs=0.05)
    assert load_force(0.0, P) == pytest.approx(-8.0, abs=0.05)
    th = np.radians(np.linspace(0, 90, 9001))
    assert np.degrees(th[np.argmax(load_force(th, P))]) == pytest.approx(61, abs=1)


@given(st.floats(0.0, math.pi / 2))
def test_torque_by_virtual_work(theta):
    assert load_torque(theta, P) == pytest.approx(load_force(theta, P) * dy_dtheta(theta, P))


# --- actuator, Eq. 9 --------------------------------------------------------------------------------------
def test_holding_pressure_peaks_then_falls():
    th = np.radians(np.linspace(0, 90, 9001))
    ph = holding_pressure(th, P) - P.p0
    k = int(np.argmax(ph))
    assert ph[k] == pytest.approx(64e3, abs=0.5e3)
    assert np.degrees(th[k]) == pytest.approx(67, abs=1.5)
    assert holding_pressure(math.radians(80), P) - P.p0 == pytest.approx(62e3, abs=0.3e3)


def test_static_opening_takes_the_rising_branch():
    assert static_opening(P.p0 + 10e3, P) == 0.0
    assert static_opening(P.p0 + 70e3, P) == pytest.approx(math.pi / 2)
    th = static_opening(P.p0 + 62e3, P)
    assert math.degrees(th) == pytest.approx(58.5, abs=0.5)
    assert holding_pressure(th, P) == pytest.approx(P.p0 + 62e3, rel=1e-5)


@given(st.floats(-1.0, 1.0))
def test_friction_opposes_motion(v):
    for p in (P, ServoParams.preset("physical")):
        f = friction_force(v, p)
        assert f * v >= 0
        assert abs(f) <= max(p.Fc, p.Fs) + 1e-12


def test_held_load_is_the_target_force_whatever_theta():
    from model.actuator import drive_force
    from model.aero import piston_load

    held = ServoParams(load_model="held_at_target")
    target = math.radians(80)
    f80 = float(load_force(target, P))
    assert f80 == pytest.approx(35.2, abs=0.05)
    for th in np.linspace(0, math.pi / 2, 19):
        assert float(piston_load(th, held, target)) == pytest.approx(f80, rel=1e-15)
        assert float(piston_load(th, P, target)) == pytest.approx(float(load_force(th, P)), rel=1e-15)
        d_held = float(drive_force(1.5e5, 0.02, th, held, target))
        d_angle = float(drive_force(1.5e5, 0.02, th, P, target))
        assert d_held - d_angle == pytest.approx(float(load_force(th, P)) - f80, abs=1e-9)
    th = np.linspace(0, 1, 5)
    assert np.shape(piston_load(th, held, target)) == th.shape
    # the static curves keep F(theta) under either model
    assert holding_pressure(0.5, held) == pytest.approx(float(holding_pressure(0.5, P)), rel=1e-15)
