"""The angle loop's margins and Nyquist count (python-control), and the stability map's classes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from model import Scenario, ServoParams, simulate
from model.linearize import linearize
from model.scenario import Controller
from model.stability import closed_loop_poles, grid, loop_margins, loop_system, map_cases
from model.sweeps import apply_case

DEG = math.pi / 180
P = ServoParams()


@pytest.fixture(scope="module")
def lin80():
    return linearize(P, 80 * DEG)


def test_loop_system_is_the_pid_times_the_plant(lin80):
    c = Controller(kp=0.1, ki=0.05, kd=0.01)
    w = np.logspace(-1, 3, 40)
    got = np.asarray(loop_system(lin80.A, lin80.B, lin80.C[0], c).frequency_response(w).complex).ravel()
    s = 1j * w
    want = (c.kp + c.ki / s + c.kd * s) * lin80.freqresp("theta", w)
    np.testing.assert_allclose(got, want, rtol=1e-9)


@pytest.mark.parametrize("kp_ma", [0.1, 0.3, 1.0, 2.0, 8.0])
def test_nyquist_count_agrees_with_the_closed_loop_poles(lin80, kp_ma):
    """Z = N + P (the open-loop pole near +2 1/s) is the number of unstable closed-loop poles."""
    c = Controller(kp=kp_ma * 1e-3 / DEG, kd=0.115e-3 / DEG)
    m = loop_margins(lin80.A, lin80.B, lin80.C[0], c)
    rhp = int(np.count_nonzero(closed_loop_poles(lin80.A, lin80.B, lin80.C[0], c).real > 0))
    assert m["open_loop_unstable"] == 1
    assert m["closed_loop_unstable"] == rhp
    assert m["stable"] == (rhp == 0)


def test_too_little_gain_cannot_hold_the_unstable_plant(lin80):
    """Below the lower gain margin the loop is unstable although a Bode reading may look fine."""
    weak = loop_margins(lin80.A, lin80.B, lin80.C[0], Controller(kp=0.1e-3 / DEG, kd=0.115e-3 / DEG))
    assert not weak["stable"] and weak["closed_loop_unstable"] == 1 and weak["encirclements"] == 0
    m = lin80.margins()  # the defaults: stable with one counter-clockwise encirclement
    assert m["stable"] and m["encirclements"] == -1 and m["closed_loop_unstable"] == 0
    assert m["gain_margin_db"] < 0  # a lower margin: the gain may fall so far, not grow
    assert m["phase_margin_deg"] == pytest.approx(48.6, abs=0.3)


def test_a_schedule_is_judged_by_its_gains_at_the_operating_point(lin80):
    """The margins of a scheduled controller are those of its gains at the linearisation point;
    the loop itself refuses a controller that still holds a schedule (its scalar gains do not act)."""
    sched = Controller(
        schedule=[
            {"setpoint": "40 deg", "kp": 0.1e-3 / DEG, "kd": 0.115e-3 / DEG},
            {"setpoint": "80 deg", "kp": 1.0e-3 / DEG, "kd": 0.115e-3 / DEG},
        ]
    )
    at80 = Controller(kp=1.0e-3 / DEG, kd=0.115e-3 / DEG)
    assert lin80.margins(sched) == lin80.margins(at80)
    with pytest.raises(ValueError, match=r"controller\.at"):
        loop_margins(lin80.A, lin80.B, lin80.C[0], sched)


def test_a_stable_plant_needs_no_encirclement():
    m = linearize(P, 50 * DEG).margins()
    assert m["open_loop_unstable"] == 0 and m["encirclements"] == 0 and m["stable"]


def test_grid_takes_parameters_and_gains_with_units():
    cases = grid({"V": ["25 mL", "50 mL"], "controller.kp": ["2 mA/deg"]})
    assert len(cases) == 2
    assert cases[1]["V"] == pytest.approx(50e-6)
    assert cases[0]["controller.kp"] == pytest.approx(2e-3 / DEG)
    with pytest.raises(ValueError, match=r"controller\.kq"):
        grid({"controller.kq": [1.0]})


def test_map_classes_agree_with_direct_runs():
    """A handful of cells, each against its own simulation."""
    sc = Scenario(kind="angle_step", target="80 deg", t_end=3.0)
    cases = [{"V": 50e-6}, {"V": 125e-6}, {"d1": 0.5e-3}, {"V": 50e-6, "controller.kp": 8e-3 / DEG}]
    rows = map_cases(P, cases, sc, hold=("n",))
    for case, row in zip(cases, rows, strict=True):
        params = {k: v for k, v in case.items() if "." not in k}
        gains = {k.split(".")[1]: v for k, v in case.items() if "." in k}
        s = sc.model_copy(update={"controller": Controller(**gains)}) if gains else sc
        m = simulate(apply_case(P, params, ("n",)), s).metrics["theta"]
        want = {None: "settles", "saturated": "saturates"}.get(m.reason, m.reason)
        assert row["class"] == want
        assert row["settling_time"] == (m.settling_time_2pct if m.settled else None)
        if want == "limit_cycle":
            assert row["amplitude"] == pytest.approx(m.detail["amplitude"])
        else:
            assert row["amplitude"] is None
    assert rows[0]["class"] == "settles" and rows[2]["class"] == "limit_cycle"


def test_a_target_no_current_holds_is_cannot_hold():
    rows = map_cases(P, [{"V": 50e-6}], Scenario(kind="angle_step", target="30 deg"))
    assert rows[0]["class"] == "cannot_hold" and "30" in rows[0]["reason"]
    assert rows[0]["settling_time"] is None


def test_a_phase_crossover_past_the_models_range_is_no_margin():
    """At 60 deg the phase only approaches -180 deg far above the fast pole: no gain margin."""
    m = linearize(P, 60 * DEG).margins()
    assert m["gain_margin_db"] is None and m["phase_crossover_w"] is None
    assert m["phase_margin_deg"] == pytest.approx(97.1, abs=0.5)


def test_a_model_error_that_is_not_the_static_check_is_a_failed_row():
    """A run that fails for another reason (here its wall-time budget) is not 'cannot_hold'."""
    sc = Scenario(
        kind="angle_step", target="80 deg", t_end=3.0, solver={"method": "LSODA", "max_wall_time": 0.01}
    )
    rows = map_cases(P, [{"V": 50e-6}], sc)
    assert rows[0]["class"] is None and rows[0]["ok"] is False and rows[0]["error"]
