"""The compiled parameter vector: one table, checked against ServoParams."""

from __future__ import annotations

import math

import pytest

from model import ServoParams
from model import compiled as C
from model.actuator import static_friction
from model.flow import critical_ratio


def test_a_field_without_a_slot_fails_loudly():
    class Wider(ServoParams):
        new_gain: float = 1.0

    table = C.SlotTable()
    for name in ServoParams.model_fields:
        if name not in C._NOT_PACKED:
            table.field(name)
    with pytest.raises(RuntimeError, match=r"no slot for new_gain .*_NOT_PACKED"):
        table.close(Wider, C._NOT_PACKED)
    assert table.close(ServoParams, C._NOT_PACKED) == len(ServoParams.model_fields) - len(C._NOT_PACKED)


def test_a_stale_slot_fails_loudly():
    table = C.SlotTable()
    for name in ServoParams.model_fields:
        table.field(name)
    table.field("gone")
    with pytest.raises(RuntimeError, match="gone packed or listed but not a field"):
        table.close(ServoParams, {})
    with pytest.raises(RuntimeError, match="declared twice"):
        table.field("p1")


def test_slots_are_numbered_in_order():
    assert C._T.names[C.I_P1] == "p1" and C._T.names[C.I_STROKE] == "stroke"
    assert len(C._T.names) == C.N_P == len(set(C._T.names))


@pytest.mark.parametrize(
    "p", [ServoParams(), ServoParams.preset("physical"), ServoParams(T0="150 degC", k=1.3)]
)
def test_pack_params_fills_fields_and_derived_slots(p):
    P = C.pack_params(p)
    for name, (i, convert) in C._T.fields.items():
        v = convert(getattr(p, name))
        assert (math.isnan(v) and math.isnan(P[i])) or P[i] == v, name
    assert P[C.I_TSUP] == p.T_supply
    assert P[C.I_FSTATIC] == static_friction(p)
    assert P[C.I_RC] == pytest.approx(critical_ratio(p.k), rel=1e-15)
    assert P[C.I_KINV] == 1.0 / p.k
    assert P[C.I_P1K] == p.p1 ** (1.0 / p.k) and P[C.I_P0K] == p.p0 ** (1.0 / p.k)
    assert P[C.I_E] == p.l2 * math.sin(p.b0) - p.l1 * math.sin(p.g0)


def test_shared_constants_have_one_home():
    from model import aero, flow, hybrid, kinds, linkage, system

    assert C.PR_LAMINAR is flow.PR_LAMINAR and C.P_FLOOR is flow.P_FLOOR
    assert C.RAD2DEG is aero.RAD2DEG and C.ROOT_FLOOR is linkage.ROOT_FLOOR
    assert (
        (C.FREE, C.LOW, C.HIGH)
        == (system.FREE, system.LOW, system.HIGH)
        == (hybrid.FREE, hybrid.LOW, hybrid.HIGH)
    )
    assert C.SHAPES is kinds.SHAPES and C.LAW_ANGLE_STEP is kinds.LAW_ANGLE_STEP


def test_scenario_slots_come_from_their_own_scenario():
    """The scenario slots are computed once per scenario object (a study's cases share one), and
    a run of another scenario, even one equal but for its target, reads its own."""
    from model import Scenario
    from model.system import make_context

    p = ServoParams()
    a = Scenario(kind="angle_step", target="80 deg")
    b = a.model_copy(update={"target": math.radians(60.0)})
    for sc in (a, b, a):
        P = C.pack(make_context(p, sc))[0]
        for i, source in C._T.scenario_slots:
            v = source(sc)
            assert (math.isnan(v) and math.isnan(P[i])) or P[i] == v, C._T.names[i]
        assert P[C.I_TARGET] == sc.target
    assert C._scenario_values(a) is C._scenario_values(a)
