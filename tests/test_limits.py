"""Limits that follow the parameters' own ranges."""

from __future__ import annotations

import math

import pytest
from pydantic import ValidationError

from model import Scenario, ServoParams
from model.linearize import linearize
from model.params import error_line


def test_a_current_profile_is_bounded_by_the_largest_i_max():
    top = ServoParams.model_fields["i_max"].json_schema_extra["maximum"]  # type: ignore[index]
    Scenario(kind="profile", profile={"of": "current", "shape": "ramp", "end": top})
    with pytest.raises(ValidationError) as exc:
        Scenario(kind="profile", profile={"of": "current", "shape": "ramp", "end": "150 mA"})
    assert "profile.end = 150 mA is outside the allowed range 0 .. 100 mA (the largest i_max)" in error_line(
        exc.value
    )
    with pytest.raises(ValidationError) as exc:
        Scenario(kind="profile", profile={"of": "setpoint", "end": "100 deg"})
    assert "profile.end = 100 deg is outside the allowed range 0 .. 90 deg" in error_line(exc.value)


def test_linearize_clips_the_input_at_the_parameters_i_max():
    p = ServoParams()
    theta = math.radians(60)
    free = linearize(p, theta)
    # an i_max just above the operating current: the upper difference is clipped there
    tight = linearize(p.model_copy(update={"i_max": free.current + 0.5e-6}), theta)
    assert tight.B[0, 0] == pytest.approx(0.75 * free.B[0, 0], rel=1e-3)
