"""Inputs that change during a run (model.inputs): one mechanism on both paths."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from model import Scenario, ServoParams, simulate
from model import compiled as C
from model.params import error_line
from model.system import (
    advance,
    context_at,
    initial_mode,
    initial_state,
    make_context,
    series_compiled,
    series_of,
    set_inputs,
)

P = ServoParams()
STEP = [{"param": "d1", "at": 1.0, "to": "0.6 mm"}]  # d1 to 60 % of its 1 mm from t = 1 s
RAMP = [{"param": "p1", "at": 1.0, "until": 2.0, "to": "150 kPa"}]  # supply falls over a second


def _with(sc: Scenario, method: str, rtol: float = 1e-6) -> Scenario:
    return sc.model_copy(update={"solver": sc.solver.model_copy(update={"method": method, "rtol": rtol})})


def _close(fast, ref):
    assert np.max(np.abs(fast["p2"] - ref["p2"])) <= 50.0  # 0.05 kPa, as the accuracy tests
    assert np.degrees(np.max(np.abs(fast["theta"] - ref["theta"]))) <= 0.02
    assert [e["event"] for e in fast.events] == [e["event"] for e in ref.events]


@pytest.mark.parametrize(
    ("kind", "changes"),
    [("feedforward_step", STEP), ("angle_step", RAMP)],
    ids=["d1-step", "p1-ramp"],
)
def test_a_change_gives_the_same_run_on_both_paths(kind, changes):
    sc = Scenario(kind=kind, target="80 deg", t_end=3.0, changes=changes)
    fast, ref = simulate(P, sc), simulate(P, _with(sc, "Radau", 1e-10))
    _close(fast, ref)
    unchanged = simulate(P, sc.model_copy(update={"changes": []}))
    assert np.max(np.abs(fast["p2"] - unchanged["p2"])) > 1e3  # the change acts


@pytest.mark.parametrize("method", ["Rodas4", "LSODA"])
def test_a_run_is_identical_to_the_unchanged_one_before_the_onset(method):
    sc = _with(Scenario(kind="feedforward_step", target="80 deg", t_end=2.0), method)
    a = simulate(P, sc)
    b = simulate(P, sc.model_copy(update={"changes": Scenario(changes=STEP).changes}))
    before = a.t < 1.0
    for name in ("p2", "y", "v", "theta", "current", "Q1", "Q2"):
        np.testing.assert_array_equal(a[name][before], b[name][before], err_msg=name)
    assert not np.array_equal(a["p2"], b["p2"])


@pytest.mark.parametrize("method", ["Rodas4", "LSODA"])
def test_changes_after_the_end_change_nothing(method):
    sc = _with(Scenario(kind="angle_step", target="70 deg", t_end=1.0), method)
    late = sc.model_copy(
        update={"changes": Scenario(changes=[{"param": "d1", "at": 5.0, "to": 5e-4}]).changes}
    )
    a, b = simulate(P, sc), simulate(P, late)
    for name in ("p2", "y", "theta", "current"):
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)
    assert a.stats == b.stats


def test_no_changes_pack_an_empty_table():
    ctx = make_context(P, Scenario())
    CH, BR = ctx.packed_schedule
    assert CH.shape == (0, 5) and BR.shape == (0,)
    assert context_at(ctx, 1.0) is ctx


def test_the_compiled_table_and_the_reference_copy_agree():
    sc = Scenario(kind="angle_step", changes=[*RAMP, {"param": "Fc", "at": 0.5, "to": 4.0}])
    ctx = make_context(P, sc)
    P0 = ctx.packed[0]
    CH, _ = ctx.packed_schedule
    for t in (0.2, 0.5, 1.0, 1.3, 2.0, 2.5):
        Pt = C.params_at(t, t, P0, CH, np.empty_like(P0))
        want = C.pack_params(context_at(ctx, t).p)
        for name, (i, _) in C._T.fields.items():
            assert Pt[i] == pytest.approx(want[i], rel=1e-15, nan_ok=True), (t, name)
        assert Pt[C.I_FSTATIC] == context_at(ctx, t).f_static
        assert Pt[C.I_P1K] == pytest.approx(want[C.I_P1K], rel=1e-15)
    X = np.vstack([np.full(40, 1.6e5), np.linspace(0, 0.02, 40), np.zeros(40), np.zeros(40), np.zeros(40)])
    t = np.linspace(0, 3, 40)
    want, got = series_of(t, X, ctx), series_compiled(t, X, ctx)
    for name in want:
        np.testing.assert_allclose(got[name], want[name], rtol=1e-9, atol=1e-15, err_msg=name)


@pytest.mark.parametrize("method", ["Rodas4", "LSODA"])
def test_inputs_set_between_advance_calls_follow_the_same_change(method):
    """A co-simulation sets p1 and the current from outside at t = 0.5 s between two calls."""
    sc = Scenario(kind="current_step", current="20 mA", t_end=1.5)
    ctx = make_context(P, sc)
    x = initial_state(ctx)
    mode, t, h, events = initial_mode(x, ctx), 0.0, None, []
    for k in range(45):
        if k == 15:
            ctx = set_inputs(ctx, t, p1="150 kPa", current="25 mA")
        x, mode, ev, h = advance(ctx, x, mode, t, t + 1 / 30, h, method=method)
        events += ev
        t += 1 / 30
    changes = [
        {"param": "p1", "at": 15 / 30, "to": "150 kPa"},
        {"param": "current", "at": 15 / 30, "to": "25 mA"},
    ]
    ref = simulate(
        P, _with(sc.model_copy(update={"changes": Scenario(changes=changes).changes}), "Radau", 1e-10)
    )
    assert abs(x[0] - ref["p2"][-1]) <= 50.0
    assert math.degrees(abs(float(ctx.theta(x[1])) - ref["theta"][-1])) <= 0.02
    assert [e["event"] for e in events] == [e["event"] for e in ref.events]


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"param": "l1", "at": 1, "to": 0.07}, "param = 'l1' cannot change (the linkage's geometry"),
        ({"param": "nonsense", "at": 1, "to": 1}, "param = 'nonsense' cannot change; allowed: p1"),
        ({"param": "d1", "at": 1, "to": "9 mm"}, "d1 = 9 mm is outside the allowed range 0.05 .. 5 mm"),
        (
            {"param": "current", "at": 0, "to": "150 mA"},
            "current = 150 mA is outside the allowed range 0 .. 100 mA",
        ),
        ({"param": "d1", "at": 1, "until": 0.5, "to": "0.6 mm"}, "until = 0.5 s must come after at = 1 s"),
    ],
)
def test_bad_changes_name_the_field(change, message):
    with pytest.raises(ValidationError) as exc:
        Scenario(changes=[change])
    assert message in error_line(exc.value)


def test_changes_of_one_parameter_must_not_overlap():
    with pytest.raises(ValidationError, match="changes of d1 overlap"):
        Scenario(
            changes=[{"param": "d1", "at": 1, "until": 2, "to": 6e-4}, {"param": "d1", "at": 1.5, "to": 5e-4}]
        )
    ok = Scenario(
        changes=[{"param": "d1", "at": 1, "until": 2, "to": 6e-4}, {"param": "d1", "at": 2, "to": 5e-4}]
    )
    rows = make_context(P, ok).schedule.rows
    assert [(r.t0, r.t1, r.v0, r.v1) for r in rows] == [(1.0, 2.0, P.d1, 6e-4), (2.0, 2.0, 6e-4, 5e-4)]
