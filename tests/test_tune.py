"""Controller tuning: the spec's parsing, the cases that limit-cycle today settle with tuned gains."""

from __future__ import annotations

import math

import pytest

from model import Scenario, ServoParams, simulate
from model.scenario import Controller
from model.sweeps import apply_case
from model.tune import Spec, parse_spec, schedule, tune

DEG = math.pi / 180


def test_spec_parses_units_and_keeps_defaults():
    s = parse_spec("phase_margin=50deg,overshoot=2%")
    assert s.phase_margin == pytest.approx(50 * DEG)
    assert s.overshoot == pytest.approx(0.02)
    assert s.settling == Spec().settling


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("phase_margin=120deg", r"phase_margin.*0 \.\. 90 deg"),
        ("margin=3", r"spec\.margin"),
        ("settling", "NAME=VALUE"),
    ],
)
def test_bad_spec_names_the_item(text, match):
    with pytest.raises(ValueError, match=match):
        parse_spec(text)


LIMIT_CYCLES = {
    "V=125mL": ServoParams(V=125e-6, load_model="angle_dependent"),
    "d1=0.5mm,n held": apply_case(ServoParams(load_model="angle_dependent"), {"d1": 0.5e-3}, ("n",)),
}


@pytest.mark.parametrize("name", list(LIMIT_CYCLES))
def test_tuned_gains_settle_the_cases_that_limit_cycle(name):
    p = LIMIT_CYCLES[name]
    sc = Scenario(kind="angle_step", target="80 deg", t_end=3.0)
    before = simulate(p, sc).metrics["theta"]
    assert not before.settled  # today's gains do not hold it
    out = tune(p, 80 * DEG, parse_spec("phase_margin=45deg,settling=1s,overshoot=5%"))
    assert out["meets_spec"], out["misses"]
    assert out["margins"]["stable"] and out["margins"]["phase_margin_deg"] >= 45
    assert out["margins"]["closed_loop_unstable"] == 0 and out["margins"]["open_loop_unstable"] == 1
    g = out["gains"]
    assert g["ki"] == 0.0 and g["kp"] > 0 and g["kd"] > 0
    after = simulate(p, sc.model_copy(update={"controller": Controller(**g)})).metrics["theta"]
    assert after.settled and after.reason is None
    assert after.settling_time_2pct <= 1.0 and after.overshoot_pct <= 5.0
    assert out["verification"]["metrics"]["settling_time_2pct"] == pytest.approx(after.settling_time_2pct)
    assert out["verification"]["saturation_chatter"] == 0


def test_a_schedule_has_a_row_per_setpoint():
    rows = schedule(ServoParams(), [60 * DEG, 80 * DEG, 30 * DEG])
    assert [r["setpoint"] for r in rows] == pytest.approx([60 * DEG, 80 * DEG, 30 * DEG])
    assert rows[0]["kp"] > 0 and rows[1]["kp"] > 0
    assert rows[2]["kp"] is None and "30" in rows[2]["reason"]  # no current holds 30 deg
