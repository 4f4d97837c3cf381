"""Parameters: units, ranges, presets and derived quantities."""

import math

import pytest
from pydantic import ValidationError

from model import Scenario, ServoParams
from model.params import error_line, parameter_table
from model.units import UnitError, from_si, to_si


def test_unit_strings():
    assert to_si("0.75 mm", "m") == pytest.approx(0.75e-3)
    assert to_si("62 kPa gauge", "Pa") == pytest.approx(163_325.0)
    assert to_si("163.3 kPa", "Pa") == pytest.approx(163_300.0)
    assert to_si("180 degC", "K") == pytest.approx(453.15)
    assert to_si("18 mA", "A") == pytest.approx(0.018)
    assert to_si("80 deg", "rad") == pytest.approx(math.radians(80))
    assert to_si("50 mL", "m^3") == pytest.approx(50e-6)
    assert to_si("10 delta_degC", "K", delta=True) == pytest.approx(10.0)
    assert to_si("10 degC", "K", delta=True) == pytest.approx(10.0)
    assert to_si(0.001, "m") == 0.001
    assert from_si(163_325.0, "Pa", "kPa gauge") == pytest.approx(62.0)
    assert from_si(453.15, "K", "degC") == pytest.approx(180.0)


@pytest.mark.parametrize("bad", ["abc", "3 mA", "", "nan mm"])
def test_unit_errors(bad):
    with pytest.raises(UnitError):
        to_si(bad, "m")


def test_defaults_are_table_1():
    p = ServoParams()
    assert pytest.approx(3674.5e-6) == p.A1
    assert pytest.approx(50e-6) == p.V
    assert p.ky == 2080.0 and p.preload == 95.264
    assert pytest.approx(453.15) == p.T2
    assert p.n == pytest.approx(0.94, abs=0.005)  # Eq. 13
    assert p.y0 == pytest.approx(45.8e-3, rel=1e-3)
    assert p.stroke_eff == pytest.approx(50.2e-3, abs=0.1e-3)
    # the paper's starting pressure, preload over area: about 26 kPa gauge
    assert (p.breakaway_pressure_no_load - p.p0) == pytest.approx(25.9e3, abs=0.2e3)
    assert (p.breakaway_pressure - p.p0) == pytest.approx(26.0e3, abs=0.2e3)


def test_strings_accepted_and_out_of_range_named():
    p = ServoParams(d1="0.75 mm", T2="130 degC", V="25 mL")
    assert p.d1 == pytest.approx(0.75e-3) and pytest.approx(403.15) == p.T2
    with pytest.raises(ValidationError) as e:
        ServoParams(d1="-1 mm")
    line = error_line(e.value)
    assert "d1" in line and "-1 mm" in line and "0.05 .. 5 mm" in line
    with pytest.raises(ValidationError) as e:
        ServoParams(V="abc")
    assert "V" in error_line(e.value) and "mL" in error_line(e.value)
    with pytest.raises(ValidationError) as e:
        ServoParams(p1=float("nan"))
    assert "p1" in error_line(e.value) and "finite" in error_line(e.value)
    with pytest.raises(ValidationError):
        ServoParams(nonsense=1.0)


def test_frozen_and_presets():
    p = ServoParams()
    with pytest.raises(ValidationError):
        p.d1 = 1.0  # type: ignore[misc]
    phys = ServoParams.preset("physical")
    assert phys.chamber == "polytropic" and phys.friction == "stick_slip" and phys.tau_tm > 0
    assert ServoParams.preset("paper") == ServoParams()
    with pytest.raises(ValueError, match="preset"):
        ServoParams.preset("nope")
    assert ServoParams.with_values(p, d1="0.75 mm").d1 == pytest.approx(0.75e-3)
    assert p.with_n(0.48).n == pytest.approx(0.48)


def test_bounds_admit_the_papers_studies():
    """Holding n = 0.94 while d1 runs 0.25..1.25 mm puts d2 at 0.175..4.375 mm; the n-family
    puts d2 at 2.06..8.22 mm; V 25..125 mL; T2 30..230 degC."""
    p = ServoParams()
    for d1 in (0.25e-3, 1.25e-3):
        ServoParams.with_values(p, d1=d1, d2=d1**2 / (4 * p.n * p.lc0))
    for n in (1.28, 0.32):
        p.with_n(n)
    ServoParams(V="25 mL")
    ServoParams(V="125 mL")
    ServoParams(T2="30 degC")
    ServoParams(T2="230 degC")


def test_parameter_table_has_units_and_ranges():
    rows = {r["name"]: r for r in parameter_table()}
    assert rows["d1"]["unit"] == "m" and rows["d1"]["display_unit"] == "mm"
    assert rows["d1"]["display_range"] == [0.05, 5.0]
    assert rows["p1"]["display_unit"] == "kPa"
    assert rows["chamber"]["choices"] == ["isothermal", "polytropic", "adiabatic"]
    assert all(r["description"] for r in rows.values())


def test_scenario_units_and_errors():
    s = Scenario(kind="angle_step", target="70 deg", controller={"kp": "3 mA/deg"})
    assert s.target == pytest.approx(math.radians(70))
    assert s.controller.kp == pytest.approx(3e-3 / math.radians(1))
    with pytest.raises(ValidationError, match="target"):
        Scenario(target="95 deg")
    with pytest.raises(ValidationError, match="current_step needs"):
        Scenario(kind="current_step")
    with pytest.raises(ValidationError, match="profile"):
        Scenario(kind="profile", profile={"of": "setpoint", "shape": "ramp", "end": "120 deg"})
