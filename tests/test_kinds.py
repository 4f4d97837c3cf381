"""Scenario kinds, solver methods and static curves: one home each, read by flags not by order."""

from __future__ import annotations

from typing import get_args

import pytest

from model import Scenario, ServoParams
from model import compiled as C
from model.kinds import LAWS, ScenarioKind, law_for
from model.scenario import SolverMethod, StartKind
from model.static import CURVES, CurveName
from model.system import _LAWS, _METHODS, make_context
from server.cli import build_parser


def test_every_kind_has_its_laws_and_every_law_its_implementations():
    assert {law.kind for law in LAWS} == set(get_args(ScenarioKind))
    assert set(_LAWS) == {law.number for law in LAWS}
    assert get_args(Scenario.model_fields["kind"].annotation) == get_args(ScenarioKind)


@pytest.mark.parametrize(
    ("sc", "name", "closed", "timedep", "target"),
    [
        (Scenario(kind="feedforward_step"), "feedforward_step", False, False, True),
        (Scenario(kind="angle_step"), "angle_step", True, False, True),
        (Scenario(kind="current_step", current="10 mA"), "current_step", False, False, False),
        (
            Scenario(kind="profile", profile={"of": "current", "end": "10 mA"}),
            "profile_current",
            False,
            True,
            False,
        ),
        (
            Scenario(kind="profile", profile={"of": "setpoint", "end": "60 deg"}),
            "profile_setpoint",
            True,
            True,
            False,
        ),
    ],
)
def test_flags_reach_the_compiled_slots(sc, name, closed, timedep, target):
    assert sc.law.name == name and sc.closed_loop is closed
    P = C.pack(make_context(ServoParams(), sc))[0]
    assert P[C.I_LAW] == sc.law.number
    assert (P[C.I_CLOSED], P[C.I_TIMEDEP], P[C.I_HAS_TARGET]) == (
        float(closed),
        float(timedep),
        float(target),
    )


def test_required_fields_are_named():
    with pytest.raises(ValueError, match=r"current_step needs 'current' \(allowed range 0 \.\. 100 mA\)"):
        Scenario(kind="current_step")
    with pytest.raises(ValueError, match="profile needs 'profile'"):
        Scenario(kind="profile")
    with pytest.raises(ValueError, match="has no law"):
        law_for("nonsense")


def _choices(parser, command, dest):
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    return tuple(next(a for a in sub._actions if a.dest == dest).choices)


def test_cli_choices_come_from_the_model():
    ap = build_parser()
    assert _choices(ap, "simulate", "scenario") == get_args(ScenarioKind)
    assert _choices(ap, "sweep", "method") == get_args(SolverMethod)
    assert _choices(ap, "simulate", "start") == get_args(StartKind)
    assert _choices(ap, "static", "curve") == get_args(CurveName) == CURVES
    assert {*_METHODS, "Rodas4"} == set(get_args(SolverMethod))
