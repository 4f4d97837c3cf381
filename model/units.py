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

_GAUGE = re.compile(r"\s*\b(gauge|g)\s*$", re.IGNORECASE)


class UnitError(ValueError):
    """A value or unit string that cannot be read, or a unit of the wrong dimension."""


@lru_cache(maxsize=1)
def _registry() -> Any:
    import pint

    return pint.UnitRegistry(autoconvert_offset_to_baseunit=True)


@lru_cache(maxsize=64)
def _si_of(unit: str) -> Any:
    """The SI base units of ``unit`` as pint understands them."""
    ureg = _registry()
    return ureg.Quantity(1.0, unit).to_base_units().units


def _parse(text: str) -> Any:
    ureg = _registry()
    try:
        return ureg.Quantity(text)
    except Exception as exc:  # pint raises several kinds; all mean "cannot read"
        raise UnitError(f"cannot read {text!r} as a number with a unit") from exc


def to_si(value: Any, unit: str, *, delta: bool = False) -> float:
    """Convert ``value`` (a number already in SI, or a string with a unit) to the SI ``unit``.

    Parameters
    ----------
    value : float or str
        A number is taken as SI and returned unchanged. A string is parsed: ``"0.75 mm"``,
        ``"62 kPa gauge"``, ``"180 degC"``. A bare number in a string (``"0.001"``) is SI.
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
    >>> to_si("180 degC", "K")
    453.15
    """
    if isinstance(value, bool):
        raise UnitError(f"expected a number or a string with a unit, got {value!r}")
    if isinstance(value, (int, float)):
        return float(value)
    if not isinstance(value, str):
        raise UnitError(f"expected a number or a string with a unit, got {value!r}")
    text = value.strip()
    if not text:
        raise UnitError("empty value")
    try:
        return float(text)
    except ValueError:
        pass
    gauge = False
    m = _GAUGE.search(text)
    if m and unit == "Pa":
        gauge = True
        text = text[: m.start()].strip()
    if delta:
        text = re.sub(r"\bdeg(ree)?_?C\b|°C", "delta_degC", text)
        text = re.sub(r"\bdeg(ree)?_?F\b|°F", "delta_degF", text)
    text = text.replace("°", " deg ").replace("%", " percent")
    q = _parse(text)
    if q.dimensionless and unit not in ("", "1", "rad"):
        # "0.001" is handled above; a dimensionless string here is a number without a unit.
        mag = float(q.to("dimensionless").magnitude)
    else:
        try:
            mag = float(q.to(unit).magnitude)
        except Exception as exc:
            raise UnitError(
                f"{value!r} is not a {_dimension_name(unit)} (expected a unit like {unit})"
            ) from exc
    if gauge:
        mag += P_ATM
    if not math.isfinite(mag):
        raise UnitError(f"{value!r} is not a finite number")
    return mag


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
