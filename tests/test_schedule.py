"""The controller's gain schedule: its checks, its one rule on both solver paths, and the tuned
schedule of the V = 125 mL case settling where single gain sets do not."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydantic import ValidationError

from model import Scenario, ServoParams, simulate
from model import compiled as C
from model.params import error_line
from model.scenario import Controller
from model.system import make_context

DEG = math.pi / 180
# `apu-servo tune --set V=125mL --set load_model=angle_dependent --schedule 4` (docs/tools.md)
TUNED = [
    {"setpoint": 0.7155849933176751, "kp": 0.19050569288126237, "ki": 0.0, "kd": 0.0016313780994147503},
    {"setpoint": 0.9948376736367679, "kp": 1.3267587059912114, "ki": 0.0, "kd": 0.05579234619868738},
    {"setpoint": 1.2740903539558606, "kp": 1.8334649444186344, "ki": 0.0, "kd": 0.1130781316845578},
    {"setpoint": 1.5533430342749532, "kp": 0.5027475376081944, "ki": 0.0, "kd": 0.07942854820809463},
]
V125 = ServoParams(V="125 mL", load_model="angle_dependent")
RAMP = {"of": "setpoint", "shape": "ramp", "start": "45 deg", "end": "75 deg", "t0": 0.3, "duration": 1.0}
SCHED = [
    {"setpoint": "40 deg", "kp": "1 mA/deg", "ki": "0.5 mA/(deg*s)", "kd": "0.05 mA*s/deg"},
    {"setpoint": "60 deg", "kp": "4 mA/deg", "kd": "0.2 mA*s/deg"},
    {"setpoint": "80 deg", "kp": "3 mA/deg", "ki": "1 mA/(deg*s)", "kd": "0.15 mA*s/deg"},
]


def _row(sp, kp=1.0, **kw):
    return {"setpoint": sp, "kp": kp, **kw}


@pytest.mark.parametrize(
    ("schedule", "words"),
    [
        ([_row("40 deg")], ["schedule has 1 row", "allowed range 2 .. 64 rows"]),
        ([_row(0.1 * j) for j in range(65)], ["65 rows", "2 .. 64"]),
        ([_row("50 deg"), _row("40 deg")], ["schedule[1].setpoint = 40 deg", "increase strictly"]),
        ([_row("50 deg"), _row("50 deg")], ["schedule[1].setpoint = 50 deg", "increase strictly"]),
        ([_row("40 deg"), _row("100 deg")], ["schedule[1].setpoint = 100 deg", "0 .. 90 deg"]),
        (
            [_row("40 deg"), _row("50 deg", kp="-1 mA/deg")],
            ["schedule[1].kp = -1 mA/deg", "0 .. 1745.33 mA/deg"],
        ),
        ([_row("40 deg"), _row("50 deg", kd="1 mA")], ["schedule[1].kd", "mA*s/deg"]),
        ([_row("40 deg"), {"kp": 1.0}], ["schedule[1].setpoint", "required"]),
        ([_row("40 deg"), _row("50 deg", Kp=1.0)], ["schedule[1].Kp"]),
        ("fast", ["schedule = 'fast'", "list of rows"]),
    ],
)
def test_a_bad_schedule_is_one_line_naming_the_row_field_value_and_range(schedule, words):
    with pytest.raises(ValidationError) as exc:
        Scenario(kind="angle_step", controller={"schedule": schedule})
    line = error_line(exc.value)
    assert "\n" not in line
    for w in words:
        assert w in line, line


def test_the_gains_are_linear_in_the_setpoint_and_held_outside():
    c = Controller(schedule=SCHED)
    kp = [float(c.gains(th * DEG)[0]) / (1e-3 / DEG) for th in (0, 40, 50, 60, 70, 80, 90)]
    assert kp == pytest.approx([1, 1, 2.5, 4, 3.5, 3, 3])
    assert c.at(50 * DEG).schedule is None and c.at(50 * DEG).kp == pytest.approx(2.5e-3 / DEG)
    assert Controller().gains(1.0) == (Controller().kp, Controller().ki, Controller().kd)


@given(st.floats(-0.5, 2.0), st.lists(st.floats(0.0, 1.5), min_size=2, max_size=8, unique=True))
def test_the_compiled_twin_follows_the_rule(sp, setpoints):
    rows = [_row(s, kp=1 + j, ki=2 * j, kd=0.1 * j * j) for j, s in enumerate(sorted(setpoints))]
    sc = Scenario(kind="profile", profile=RAMP, controller={"schedule": rows})
    P = C.pack(make_context(ServoParams(), sc))[0]
    assert P[C.I_NSCHED] == len(rows) and P.size == C.N_P + 4 * len(rows)
    want = [float(g) for g in sc.controller.gains(sp)]
    assert C.scheduled_gains(sp, P) == pytest.approx(want, rel=1e-12, abs=1e-15)


def test_a_step_packs_the_gains_at_its_target_and_no_table():
    sc = Scenario(kind="angle_step", target="50 deg", controller={"schedule": SCHED})
    P = C.pack(make_context(ServoParams(), sc))[0]
    assert P.size == C.N_P and P[C.I_NSCHED] == 0
    assert [P[C.I_KP], P[C.I_KI], P[C.I_KD]] == pytest.approx(
        [float(g) for g in sc.controller.gains(50 * DEG)]
    )
    plain = C.pack(make_context(ServoParams(), Scenario(kind="angle_step", target="50 deg")))[0]
    assert plain.size == C.N_P and plain[C.I_NSCHED] == 0


def _equal_rows(c: Controller) -> list[dict]:
    return [_row(s, kp=c.kp, ki=c.ki, kd=c.kd) for s in ("30 deg", "60 deg", "85 deg")]


@pytest.mark.parametrize("method", ["Rodas4", "LSODA"])
@pytest.mark.parametrize(
    "base",
    [
        Scenario(kind="angle_step", target="70 deg", t_end=1.5, controller={"ki": "1 mA/(deg*s)"}),
        Scenario(kind="profile", profile=RAMP, t_end=1.5, controller={"ki": "1 mA/(deg*s)"}),
    ],
    ids=["step", "ramp"],
)
def test_equal_rows_give_the_scalar_gains_run(method, base):
    base = base.model_copy(update={"solver": base.solver.model_copy(update={"method": method})})
    c = base.controller
    flat = base.model_copy(
        update={"controller": Controller(**{**c.model_dump(), "schedule": _equal_rows(c)})}
    )
    a, b = simulate(ServoParams(), base), simulate(ServoParams(), flat)
    for name in ("p2", "theta", "current"):
        np.testing.assert_array_equal(a[name], b[name])


def test_a_scheduled_ramp_agrees_on_both_paths():
    """The compiled path against a tight scipy reference, as tests/test_fast_accuracy.py does."""
    p = ServoParams()
    sc = Scenario(kind="profile", profile=RAMP, t_end=2.0, controller={"schedule": SCHED})
    fast = simulate(p, sc)
    assert fast.stats["method"] == "Rodas4"
    ref = simulate(
        p, sc.model_copy(update={"solver": sc.solver.model_copy(update={"method": "Radau", "rtol": 1e-10})})
    )
    assert np.max(np.abs(fast["p2"] - ref["p2"])) <= 50.0  # 0.05 kPa
    assert np.degrees(np.max(np.abs(fast["theta"] - ref["theta"]))) <= 0.02
    # and the schedule acts: the run differs from the default gains' run
    plain = simulate(p, sc.model_copy(update={"controller": Controller()}))
    assert np.degrees(np.max(np.abs(plain["theta"] - fast["theta"]))) > 0.1


def _settles(controller, target_deg):
    sc = Scenario(kind="angle_step", target=f"{target_deg} deg", controller=controller)
    m = simulate(V125, sc).metrics["theta"]
    return m.settled, m.reason


@pytest.mark.parametrize("target", [41.0, 73.0, 80.0, 89.0])
def test_the_tuned_schedule_settles_across_the_range(target):
    settled, reason = _settles({"schedule": TUNED}, target)
    assert settled and reason is None


def test_single_gain_sets_do_not_settle_across_the_range():
    """Where the schedule settles (above), the default gains fall on the stop at 89 deg and keep
    moving at 80 deg, and the gains tuned at 41 deg (the schedule's first row) limit-cycle at 80."""
    first = {k: TUNED[0][k] for k in ("kp", "ki", "kd")}
    assert _settles({}, 89.0) == (False, "on_stop")
    assert _settles({}, 80.0) == (False, "still_moving")
    assert _settles(first, 41.0) == (True, None)
    assert _settles(first, 80.0) == (False, "limit_cycle")


def test_the_loop_margins_use_the_schedules_gains_at_the_operating_point():
    from model.linearize import linearize

    lin = linearize(ServoParams(), 70 * DEG)
    c = Controller(schedule=SCHED)
    assert lin.margins(c) == lin.margins(c.at(70 * DEG))
    assert lin.margins(c) != lin.margins(Controller())
