"""Typed values: a number, then a unit expression read as units only, with clear refusals."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from model.units import MAX_LENGTH, UnitError, to_si


@pytest.mark.parametrize(
    ("text", "unit", "want"),
    [
        ("180 °C", "K", 453.15),
        ("180°C", "K", 453.15),
        ("80°", "rad", math.radians(80)),
        ("2 mA/deg", "A/rad", 2e-3 / math.radians(1)),
        ("1 mA/(deg*s)", "A/(rad*s)", 1e-3 / math.radians(1)),
        ("3 mm^2", "m^2", 3e-6),
        ("3 mm**2", "m^2", 3e-6),
        ("1.5e2 mm", "m", 0.15),
        ("-30 kPa", "Pa", -30e3),
        ("5 %", "1", 0.05),
        ("62 kPa gauge", "Pa", 163_325.0),
    ],
)
def test_accepted(text, unit, want):
    assert to_si(text, unit) == pytest.approx(want, rel=1e-12)


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("3**3**15 mm", "small integer powers"),  # an exponent tower: refused before any arithmetic
        ("3 m**3**3", "small integer powers"),
        ("2,5", "decimal point"),
        ("8,25 N", "decimal point, not a comma ('8.25 N')"),
        ("0,75 mm", "decimal point"),
        ("0.075 percent", "no dimension"),
        ("mm", "a number is needed"),
        ("3 mm \N{SLIGHTLY SMILING FACE}", "has no meaning"),
        ("3 mA", "not a length"),
        ("nan mm", "a number is needed"),
        ("1" * 400 + " mm", "too long"),
        ("3 mm; x", "has no meaning"),
    ],
)
def test_refused_with_a_reason(text, says):
    with pytest.raises(UnitError) as exc:
        to_si(text, "m")
    assert says in str(exc.value)


def test_huge_numbers_are_not_finite():
    with pytest.raises(UnitError, match="finite"):
        to_si("1e999 mm", "m")
    with pytest.raises(UnitError, match="too large"):
        to_si(10**400, "m")


@settings(max_examples=500, deadline=None)
@given(st.text(max_size=MAX_LENGTH + 8))
def test_any_text_parses_or_is_refused_cleanly(text):
    try:
        out = to_si(text, "m")
    except UnitError:
        return
    assert math.isfinite(out)


@settings(max_examples=300, deadline=None)
@given(
    st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False),
    st.sampled_from([("mm", 1e-3), ("m", 1.0), ("um", 1e-6), ("km", 1e3)]),
)
def test_numbers_in_units_round_trip(x, unit):
    name, scale = unit
    assert to_si(f"{x!r} {name}", "m") == pytest.approx(x * scale, rel=1e-12, abs=1e-300)
