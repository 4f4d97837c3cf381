"""Faults (model.faults): each fault's physics, both paths, the healthy run before the onset, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from model import Scenario, ServoParams, simulate
from model.actuator import static_opening
from model.faults import FAULT_KINDS, Fault, parse_compact
from model.flow import static_pressure
from model.params import DEG, error_line
from model.system import ModelError, make_context
from model.torque_motor import gap

P = ServoParams()
ONE_OF_EACH = {
    "orifice_clog": "orifice_clog=0.6@1",
    "chamber_leak": "chamber_leak=0.3mm@1",
    "nozzle_block": "nozzle_block=0.5@1~1.5",
    "spring_weak": "spring_weak=0.5@1",
    "piston_drag": "piston_drag=3@0.2",
    "supply_drop": "supply_drop=-30kPa@1",
    "motor_stuck": "motor_stuck@1",
    "sensor_bias": "sensor_bias=0.5deg/s@1",
}


def _with(sc: Scenario, method: str, rtol: float = 1e-6) -> Scenario:
    return sc.model_copy(update={"solver": sc.solver.model_copy(update={"method": method, "rtol": rtol})})


def _open_loop(fault: str, current: str = "12 mA", t_end: float = 4.0) -> tuple[float, float]:
    """The final p2 and theta of an open-loop current step with ``fault``."""
    r = simulate(P, Scenario(kind="current_step", current=current, t_end=t_end, faults=[fault]))
    return float(r["p2"][-1]), float(r["theta"][-1])


def test_every_kind_has_an_example():
    assert set(ONE_OF_EACH) == set(FAULT_KINDS)


@pytest.mark.parametrize("kind", FAULT_KINDS)
def test_a_fault_gives_the_same_run_on_both_paths(kind):
    sc = Scenario(kind="angle_step", target="60 deg", t_end=2.5, faults=[ONE_OF_EACH[kind]])
    fast, ref = simulate(P, sc), simulate(P, _with(sc, "LSODA", 1e-9))
    assert np.max(np.abs(fast["p2"] - ref["p2"])) <= 50.0
    assert np.degrees(np.max(np.abs(fast["theta"] - ref["theta"]))) <= 0.02
    healthy = simulate(P, sc.model_copy(update={"faults": []}))
    assert np.max(np.abs(fast["theta"] - healthy["theta"])) > 1e-4  # the fault acts


@pytest.mark.parametrize("method", ["Rodas4", "LSODA"])
@pytest.mark.parametrize("kind", ["chamber_leak", "motor_stuck", "sensor_bias", "spring_weak"])
def test_a_run_is_identical_to_the_healthy_one_before_the_onset(kind, method):
    sc = _with(Scenario(kind="angle_step", target="60 deg", t_end=1.5), method)
    a = simulate(P, sc)
    b = simulate(P, sc.model_copy(update={"faults": [Fault.model_validate(ONE_OF_EACH[kind])]}))
    before = a.t < 1.0
    for name in ("p2", "y", "v", "theta", "current", "Q1", "Q2"):
        np.testing.assert_array_equal(a[name][before], b[name][before], err_msg=name)


def test_a_chamber_leak_lowers_the_steady_p2_as_the_static_solve_predicts():
    x1 = float(gap(0.012, P))
    healthy, leaky = static_pressure(x1, P), static_pressure(x1, P, d_leak=0.3e-3)
    assert healthy - leaky > 1e3  # the leak matters
    p2, _ = _open_loop("chamber_leak=0.3mm@1")
    assert p2 == pytest.approx(leaky, abs=5.0)


@pytest.mark.parametrize(
    ("fault", "changed"),
    [
        ("orifice_clog=0.6@1", {"d1": 0.6e-3}),
        ("orifice_clog=0.8mm@1~2", {"d1": 0.8e-3}),
        ("nozzle_block=0.7@1", {"d2": 0.7 * 2.8e-3}),
        ("supply_drop=-30kPa@1", {"p1": P.p1 - 30e3}),
        ("supply_drop=170kPa@1", {"p1": 170e3}),
    ],
)
def test_a_restriction_or_supply_fault_moves_the_static_balance(fault, changed):
    p2, _ = _open_loop(fault)
    assert p2 == pytest.approx(static_pressure(float(gap(0.012, P)), P.model_copy(update=changed)), abs=5.0)


def test_a_weak_spring_opens_the_plate_as_the_static_balance_of_the_weaker_spring():
    p2, theta = _open_loop("spring_weak=0.7@1", current="8 mA", t_end=6.0)
    weak = P.model_copy(update={"ky": 0.7 * P.ky, "preload": 0.7 * P.preload})
    assert p2 == pytest.approx(static_pressure(float(gap(0.008, P)), P), abs=5.0)  # flows unchanged
    band = math.degrees(abs(float(static_opening(p2 + P.Fc / P.A1, weak)) - float(static_opening(p2, weak))))
    assert math.degrees(theta) == pytest.approx(math.degrees(float(static_opening(p2, weak))), abs=band + 0.1)


def test_a_sensor_bias_shifts_the_held_angle_by_the_bias():
    sc = Scenario(
        kind="angle_step",
        target="60 deg",
        t_end=10.0,
        controller={"ki": "2 mA/(deg*s)"},  # the integral removes the proportional offset
        faults=["sensor_bias=3deg@2"],
    )
    r = simulate(P, sc)
    assert math.degrees(float(r["theta"][-1])) == pytest.approx(57.0, abs=0.05)


def test_a_sensor_drift_is_a_bias_growing_at_its_rate():
    ctx = make_context(P, Scenario(kind="angle_step", faults=["sensor_bias=0.5deg/s@1"]))
    assert ctx.schedule.values_at(3.0, 1.0)["sensor_bias"] == pytest.approx(1.0 * DEG)
    ramp = make_context(P, Scenario(kind="angle_step", faults=["sensor_bias=0.5deg/s@1~2"]))
    assert ramp.schedule.values_at(3.0, 2.0)["sensor_bias"] == pytest.approx(0.5 * DEG)  # stops at 2 s


@pytest.mark.parametrize("preset", ["paper", "physical"])
@pytest.mark.parametrize("method", ["Rodas4", "LSODA"])
def test_a_stuck_motor_holds_the_current_of_the_onset(preset, method):
    p = ServoParams.preset(preset)
    sc = _with(Scenario(kind="angle_step", target="60 deg", t_end=2.0, faults=["motor_stuck@0.3"]), method)
    r = simulate(p, sc)
    after = r.t > 0.3
    i = r["current"][after]
    assert np.ptp(i) == 0.0
    healthy = simulate(p, sc.model_copy(update={"faults": []}))
    k = int(np.searchsorted(r.t, 0.3))
    assert i[0] == pytest.approx(float(healthy["current"][k - 1]), rel=0.2)  # about where it was
    assert np.ptp(healthy["current"][after]) > 1e-4  # healthy, the controller moves it


def test_piston_drag_slows_the_piston_under_the_smooth_friction():
    sc = Scenario(kind="feedforward_step", target="80 deg", t_end=3.0)
    healthy = simulate(P, sc)
    dragged = simulate(P, sc.model_copy(update={"faults": [Fault(kind="piston_drag", size=3)]}))
    k = int(np.searchsorted(healthy.t, 1.0))
    assert dragged["theta"][k] < healthy["theta"][k]


def test_the_compact_form():
    assert parse_compact("supply_drop=-30kPa@1~2") == {
        "kind": "supply_drop",
        "size": "-30kPa",
        "at": "1",
        "until": "2",
    }
    f = Fault.model_validate("chamber_leak=0.3mm@1s")
    assert (f.kind, f.at, f.until) == ("chamber_leak", 1.0, None)
    assert f.effect() == ("diameter", pytest.approx(3e-4))


@pytest.mark.parametrize(
    ("fault", "words"),
    [
        ("valve_gone=1@1", ["valve_gone", "allowed", "orifice_clog"]),
        ("orifice_clog=1.5@1", ["orifice_clog", "1.5", "0 .. 1"]),
        ("orifice_clog@1", ["orifice_clog", "needs a size"]),
        ("chamber_leak=9mm@1", ["chamber_leak", "9 mm", "0 .. 5 mm"]),
        ("chamber_leak=0.3 kPa@1", ["chamber_leak", "diameter"]),
        ("motor_stuck=2@1", ["motor_stuck", "no size"]),
        ("motor_stuck@1~2", ["motor_stuck", "no ramp"]),
        ("piston_drag=-1@1", ["piston_drag", "factor"]),
        ("sensor_bias=3 mm@1", ["sensor_bias", "deg"]),
        ("nozzle_block=0@1", ["nozzle_block", "remaining fraction"]),
        ("spring_weak=0.5@2~1", ["spring_weak", "until"]),
    ],
)
def test_a_bad_fault_is_refused_naming_it(fault, words):
    with pytest.raises(ValidationError) as info:
        Scenario(faults=[fault])
    msg = error_line(info.value)
    for w in words:
        assert w in msg, msg


def test_overlapping_faults_of_one_kind_are_refused():
    with pytest.raises(ValidationError, match="faults orifice_clog overlap"):
        Scenario(faults=["orifice_clog=0.8@1~3", "orifice_clog=0.5@2"])


def test_a_fault_past_the_parameter_range_is_a_model_error_naming_it():
    with pytest.raises(ModelError, match=r"supply_drop: p1 would be .* outside"):
        make_context(P, Scenario(faults=["supply_drop=-100kPa@1"]))


def test_a_job_case_carries_the_scenario_s_faults():
    from model.batch import run_batch

    sc = Scenario(kind="current_step", current="12 mA", t_end=3.0, faults=["chamber_leak=0.3mm@1"])
    data = sc.model_dump()  # as a job stores it (JSON) and a worker reads it
    healthy, leaky = (
        run_batch(({}, [{"d1": 1e-3}], s, (), False))[0] for s in ({**data, "faults": []}, data)
    )
    assert healthy["ok"] and leaky["ok"]
    assert leaky["p2.final_value"] < healthy["p2.final_value"] - 1e3


def test_the_leak_s_compiled_twin_matches_the_reference():
    from model import compiled as C
    from model.flow import q_leak

    P = C.pack_params(ServoParams())
    P[C.I_LEAK] = 0.3e-3
    for p2 in (101.325e3, 101.5e3, 150e3, 188e3):
        assert C.q_leak(p2, P) == pytest.approx(float(q_leak(p2, 0.3e-3, ServoParams())), rel=1e-12)
