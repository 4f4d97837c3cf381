"""Unit strings for values that people type.

Every value inside the model is SI (Pa absolute, m, m^3, K, s, rad, A, N). Where a person types a
value (CLI, REST, Python), a string with a unit is accepted too: ``"0.75 mm"``, ``"180 degC"``,
``"18 mA"``, ``"80 deg"``. Conventions:

* A pressure string is absolute unless it says ``gauge``: ``"163.3 kPa"`` equals ``"62 kPa gauge"``
  (gauge is relative to the standard atmosphere, 101.325 kPa, the default ambient ``p0``).
* A temperature is absolute (``"180 degC"`` is 453.15 K); a *difference* of temperature, such as a
  tolerance, is written as a delta: ``"10 K"`` or ``"10 delta_degC"`` (see :func:`to_si` with
  ``delta=True``).

The parsing uses `pint <https://pint.readthedocs.io>`_, loaded on first use so that importing the
model stays fast.
"""

from __future__ import annotations

import math
import re
from functools import lru_cache
from typing import Any

P_ATM = 101_325.0  # Pa, the reference of "gauge" pressures
MAX_LENGTH = 64  # characters of a typed value; longer is refused before any parsing

# A typed value is a decimal or scientific number, then a unit expression of names with small
# integer powers joined by "*", "/" or spaces (parentheses allowed). Nothing else reaches pint, so
# no arithmetic on numbers is ever evaluated and the cost of a parse is bounded by the length.
_NUMBER = re.compile(r"\s*([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d{1,4})?)\s*(.*?)\s*$")
_NAME = r"[A-Za-z_µμΩ°%][A-Za-z_0-9µμΩ]*"
_TERM = rf"\(*{_NAME}(?:(?:\*\*|\^)[+-]?\d{{1,2}})?\)*"  # a name with a small integer power
_UNIT = re.compile(rf"{_TERM}(?:(?:\s*[*/]\s*|\s+){_TERM})*")  # a separator between every two
_GAUGE = re.compile(r"\s*\b(gauge|g)\s*$", re.IGNORECASE)


class UnitError(ValueError):
    """A value or unit string that cannot be read, or a unit of the wrong dimension."""


@lru_cache(maxsize=1)
def _registry() -> Any:
    import pint

    return pint.UnitRegistry(autoconvert_offset_to_baseunit=True)


@lru_cache(maxsize=256)
def _units(text: str) -> Any:
    """The pint units of a unit expression (units only: numbers never reach pint's parser)."""
    if text.count("(") != text.count(")") or text.count("(") > 3:
        raise UnitError(f"cannot read the unit {text!r}: unbalanced or too deep parentheses")
    try:
        return _registry().parse_units(text)
    except Exception as exc:  # pint raises several kinds; all mean "no such unit"
        raise UnitError(f"cannot read the unit {text!r}") from exc


def _split(text: str) -> tuple[float, str]:
    """A typed value's number and unit expression, checked character by character."""
    if len(text) > MAX_LENGTH:
        raise UnitError(f"a value of {len(text)} characters is too long (at most {MAX_LENGTH})")
    if "," in text:
        fixed = text.replace(",", ".")
        raise UnitError(f"cannot read {text!r}: use a decimal point, not a comma ({fixed!r})")
    odd = [c for c in text if not (c.isascii() and (c.isalnum() or c in " .+-*/^()_%")) and c not in "µμΩ°"]
    if odd:
        raise UnitError(f"cannot read {text!r}: the character {odd[0]!r} has no meaning in a value")
    m = _NUMBER.fullmatch(text)
    if m is None:
        if text[:1].isalpha() or text[:1] in "°%(":
            raise UnitError(f"cannot read {text!r}: a number is needed before the unit")
        raise UnitError(f"cannot read {text!r} as a number with a unit")
    number, unit = m.group(1), m.group(2)
    if unit and not _UNIT.fullmatch(unit):
        raise UnitError(
            f"cannot read the unit {unit!r} of {text!r}: a unit is names with small integer powers "
            "joined by '*', '/' or spaces (e.g. 'mm', 'kPa', 'mA*s/deg')"
        )
    return float(number), unit


def _normalise(unit: str, *, delta: bool) -> str:
    """The degree sign and percent as pint spells them; temperatures as deltas if asked."""
    unit = re.sub(r"°\s*C\b", "degC", unit)
    unit = re.sub(r"°\s*F\b", "degF", unit)
    unit = unit.replace("°", "deg").replace("%", "percent")
    if delta:
        unit = re.sub(r"\bdeg(ree)?_?C\b", "delta_degC", unit)
        unit = re.sub(r"\bdeg(ree)?_?F\b", "delta_degF", unit)
    return unit


def to_si(value: Any, unit: str, *, delta: bool = False) -> float:
    """Convert ``value`` (a number already in SI, or a string with a unit) to the SI ``unit``.

    Parameters
    ----------
    value : float or str
        A number is taken as SI and returned unchanged. A string is a decimal or scientific
        number, then a unit: ``"0.75 mm"``, ``"62 kPa gauge"``, ``"180 degC"`` (or ``"180 °C"``).
        A bare number in a string (``"0.001"``) is SI. Refused, with a message that says why: a
        decimal comma (``"2,5"``), a unit with no number, arithmetic (``"3**3 mm"``), characters
        that mean nothing in a value, a unit of another dimension, and a dimensionless unit
        (``"0.075 percent"``) for a dimensional quantity.
    unit : str
        The SI unit the caller expects (``"m"``, ``"Pa"``, ``"K"``, ``"rad"``, ``"A"`` ...); its
        dimension is checked.
    delta : bool
        Read temperatures as differences (``"10 degC"`` means 10 K), for tolerances.

    Returns
    -------
    float

    Examples
    --------
    >>> to_si("0.75 mm", "m")
    0.00075
    >>> round(to_si("62 kPa gauge", "Pa"))
    163325
    >>> to_si("180 °C", "K")
    453.15
    >>> to_si("0,75 mm", "m")
    Traceback (most recent call last):
    ...
    model.units.UnitError: cannot read '0,75 mm': use a decimal point, not a comma ('0.75 mm')
    """
    if isinstance(value, bool):
        raise UnitError(f"expected a number or a string with a unit, got {value!r}")
    if isinstance(value, (int, float)):
        try:
            out = float(value)
        except OverflowError:  # an int of hundreds of digits
            raise UnitError("a number too large to be finite") from None
        if not math.isfinite(out):
            raise UnitError("not a finite number")
        return out
    if not isinstance(value, str):
        raise UnitError(f"expected a number or a string with a unit, got {type(value).__name__}")
    text = value.strip()
    if not text:
        raise UnitError("empty value")
    gauge = False
    m = _GAUGE.search(text)
    if m and unit == "Pa":
        gauge = True
        text = text[: m.start()].strip()
    number, unit_text = _split(text)
    if not math.isfinite(number):
        raise UnitError(f"{value!r} is not a finite number")
    if not unit_text:
        return number + (P_ATM if gauge else 0.0)
    mag = _convert(number, _normalise(unit_text, delta=delta), unit, value)
    if gauge:
        mag += P_ATM
    if not math.isfinite(mag):
        raise UnitError(f"{value!r} is not a finite number")
    return mag


def _convert(number: float, unit_text: str, unit: str, value: str) -> float:
    """``number`` in ``unit_text``, expressed in the SI ``unit``, with the dimension checked."""
    units = _units(unit_text)
    ureg = _registry()
    q = ureg.Quantity(number, units)
    if q.dimensionless and unit not in ("", "1", "rad"):
        raise UnitError(
            f"{value!r} has no dimension: a {_dimension_name(unit)} is expected (a unit like {unit})"
        )
    try:
        return float(q.to(unit).magnitude)
    except Exception as exc:
        raise UnitError(f"{value!r} is not a {_dimension_name(unit)} (expected a unit like {unit})") from exc


def from_si(value: float, unit: str, display: str) -> float:
    """Express an SI ``value`` in the display unit (``"kPa gauge"``, ``"degC"``, ``"mm"`` ...)."""
    if display in ("", unit):
        return float(value)
    if display.endswith(" gauge"):
        return from_si(value - P_ATM, unit, display[: -len(" gauge")])
    if display == "degC" and unit == "K":
        return float(value) - 273.15
    ureg = _registry()
    return float(ureg.Quantity(value, unit).to(display).magnitude)


def _dimension_name(unit: str) -> str:
    return {
        "m": "length",
        "m^3": "volume",
        "m^2": "area",
        "Pa": "pressure",
        "K": "temperature",
        "s": "time",
        "rad": "angle",
        "A": "current",
        "N": "force",
        "kg": "mass",
    }.get(unit, f"quantity in {unit}")
