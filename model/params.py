"""Parameters of the servo valve: the paper's Table 1, the calibrated unknowns, and the extensions.

Every value is SI. Each field's schema carries ``unit`` (SI), ``display_unit`` (what people read:
mm, mL, degC, kPa gauge, mA, deg), ``minimum`` and ``maximum`` (the allowed range) and a
description that says where the value comes from. A value outside its range raises a
:class:`pydantic.ValidationError` whose message names the field, the value and the range.

Derived quantities (the throttling ratio ``n``, the spring offset ``y0``, the stroke, the breakaway
pressure) live here and nowhere else.

The presets:

``paper``
    the paper's equations as printed: Eq. 3's uncapped curtain area, the isothermal
    fixed-volume chamber, static torque motor, smooth Coulomb friction, the load F(theta) at
    every instant; calibrated as ``docs/model.md`` explains so that the baseline response time
    is 0.632 s.
``physical``
    the extensions on: the nozzle's vent limited by its bore, a chamber whose volume grows with
    the stroke, filled adiabatically (polytropic exponent k, gas temperature held at T2),
    Stribeck friction and a first-order lag of the torque-motor armature.
"""

from __future__ import annotations

import functools
import math
import types
import typing
from typing import Any, Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator

from .units import UnitError, from_si, to_si

DEG = math.pi / 180.0

# The chamber equations (ServoParams.chamber), in the order the compiled path numbers them.
ChamberModel = Literal["isothermal", "polytropic", "adiabatic"]
CHAMBERS: tuple[str, ...] = get_args(ChamberModel)

# The headings the parameters are shown under, in their order (each field names its own).
GROUPS: tuple[str, ...] = (
    "Supply and gas",
    "Restrictions",
    "Chamber",
    "Piston and spring",
    "Linkage",
    "Torque motor",
    "Aerodynamic load",
)


def _q(
    default: Any,
    unit: str,
    display: str,
    lo: float | None,
    hi: float | None,
    description: str,
    *,
    nullable: bool = False,
    group: str | None = None,
) -> Any:
    """A physical field: its SI unit, display unit, range and description live in the schema;
    ``group`` is the heading it is shown under (one of :data:`GROUPS`)."""
    extra: dict[str, Any] = {"unit": unit, "display_unit": display}
    if group is not None:
        extra["group"] = group
    if lo is not None:
        extra["minimum"] = lo
    if hi is not None:
        extra["maximum"] = hi
    if lo is not None and hi is not None:
        extra["display_range"] = [_disp(lo, unit, display), _disp(hi, unit, display)]
    if nullable:
        extra["nullable"] = True
    return Field(default, description=description, json_schema_extra=extra)


def _disp(v: float, unit: str, display: str) -> float:
    try:
        return float(f"{from_si(v, unit, display):.6g}")
    except Exception:  # display unit unknown to the unit library: show SI
        return v


def display_conversion(unit: str, display: str) -> tuple[float, float]:
    """``(scale, offset)`` with ``display = si * scale + offset`` (pint, the project's gauge rule).

    >>> display_conversion("m", "mm")
    (1000.0, 0.0)
    >>> display_conversion("K", "degC")
    (1.0, -273.15)
    """
    try:
        offset = from_si(0.0, unit, display)
        scale = from_si(1.0, unit, display) - offset
    except Exception:  # display unit unknown to the unit library: shown in SI
        return 1.0, 0.0
    return float(f"{scale:.12g}"), float(f"{offset:.12g}")


def field_meta(model: type[BaseModel], name: str) -> dict[str, Any]:
    """The unit, display unit and range of a field (empty for non-physical fields); a new dict
    each call (the caller may change it)."""
    return dict(_field_meta(model, name))


@functools.cache
def _field_meta(model: type[BaseModel], name: str) -> dict[str, Any]:
    # read once per field: every case of a study vets its values against it
    extra = model.model_fields[name].json_schema_extra
    if not isinstance(extra, dict):
        return {}
    meta = dict(extra)
    meta.pop("group", None)
    return meta


def field_group(model: type[BaseModel], name: str) -> str | None:
    """The heading a field is shown under (see :data:`GROUPS`), or None."""
    extra = model.model_fields[name].json_schema_extra
    group = extra.get("group") if isinstance(extra, dict) else None
    return group if isinstance(group, str) else None


def check_physical(model: type[BaseModel], name: str, value: Any, *, parse: bool) -> Any:
    """Parse a unit string and check the range; the one place where a physical value is vetted."""
    meta = _field_meta(model, name)  # read only
    if not meta or value is None:
        return value
    unit, display = meta["unit"], meta["display_unit"]
    if parse:
        if isinstance(value, (str, int, float)) and not isinstance(value, bool):
            try:
                return to_si(value, unit)
            except UnitError as exc:
                raise ValueError(f"{name}: {exc}; allowed range {_range_text(meta)}") from None
        return value
    if not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ValueError(f"{name} = {value!r} is not a finite number; allowed range {_range_text(meta)}")
    lo, hi = meta.get("minimum"), meta.get("maximum")
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        shown = _disp(value, unit, display)
        raise ValueError(f"{name} = {shown:g} {display} is outside the allowed range {_range_text(meta)}")
    return value


def range_text(lo: float | None, hi: float | None, unit: str, display: str | None = None) -> str:
    """An SI range shown in the display unit: the one formatter of every "allowed range".

    The conversion is the unit library's (:func:`model.units.from_si`), never a hand scale; a
    missing bound shows as ``-inf`` / ``inf``.

    >>> range_text(0.05e-3, 5e-3, "m", "mm")
    '0.05 .. 5 mm'
    >>> import math
    >>> range_text(0.0, math.pi / 2, "rad", "deg")
    '0 .. 90 deg'
    >>> range_text(0.0, None, "s")
    '0 .. inf s'
    """
    shown = display or unit

    def show(v: float | None, missing: str) -> str:
        return missing if v is None else f"{_disp(v, unit, shown):g}"

    return f"{show(lo, '-inf')} .. {show(hi, 'inf')} {shown}".rstrip()


def _range_text(meta: dict[str, Any]) -> str:
    """The allowed range of a field's metadata (``unit``, ``display_unit``, ``minimum``, ``maximum``)."""
    return range_text(meta.get("minimum"), meta.get("maximum"), meta["unit"], meta.get("display_unit"))


def error_line(exc: BaseException) -> str:
    """One line naming the field, the value and the allowed range (CLI, job rows, API details)."""
    errors = getattr(exc, "errors", None)
    if callable(errors):
        parts = []
        for e in errors():
            msg = str(e.get("msg", "")).removeprefix("Value error, ")
            loc = ".".join(str(x) for x in e.get("loc", ()) if x != "__root__")
            field = loc.split(".")[-1] if loc else ""
            if field and not msg.startswith(field):
                msg = f"{loc}: {msg}"
            parts.append(msg)
        return "; ".join(parts)
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


class _Physical(BaseModel):
    """Base of models whose float fields are physical quantities with units and ranges."""

    model_config = ConfigDict(frozen=True, extra="forbid", validate_default=False)

    @field_validator("*", mode="before")
    @classmethod
    def _parse_units(cls, v: Any, info: ValidationInfo) -> Any:
        assert info.field_name is not None
        return check_physical(cls, info.field_name, v, parse=True)

    @field_validator("*", mode="after")
    @classmethod
    def _check_range(cls, v: Any, info: ValidationInfo) -> Any:
        assert info.field_name is not None
        return check_physical(cls, info.field_name, v, parse=False)


class ServoParams(_Physical):
    """All parameters of the servo valve, SI. ``ServoParams()`` is the ``paper`` preset.

    Examples
    --------
    >>> p = ServoParams()
    >>> round(p.n, 2)
    0.94
    >>> p2 = p.model_copy(update={"d1": 0.75e-3})       # no validation: use with_values for strings
    >>> ServoParams.with_values(p, d1="0.75 mm").d1
    0.00075
    """

    # --- supply and gas -----------------------------------------------------------------------
    p1: float = _q(
        188.1e3,
        "Pa",
        "kPa",
        110e3,
        1000e3,
        "Supply pressure from the reducing valve, absolute. Not given by the paper: "
        "calibrated so that the baseline p2 settling time is 0.632 s (C1 = 0.55).",
        group="Supply and gas",
    )
    p0: float = _q(
        101.325e3, "Pa", "kPa", 50e3, 110e3, "Ambient pressure the nozzle vents to.", group="Supply and gas"
    )
    T2: float = _q(
        453.15,
        "K",
        "degC",
        200.0,
        700.0,
        "Gas temperature in the control chamber (supply temperature), Table 1: 180 degC.",
        group="Supply and gas",
    )
    T0: float | None = _q(
        None,
        "K",
        "degC",
        200.0,
        700.0,
        "Supply gas temperature; follows T2 when not set (the paper's temperature study moves both).",
        nullable=True,
        group="Supply and gas",
    )
    C1: float = _q(
        0.55,
        "1",
        "1",
        0.05,
        1.0,
        "Discharge (flow) coefficient of both restrictions. Not given: calibrated.",
        group="Supply and gas",
    )
    k: float = _q(1.4, "1", "1", 1.05, 1.7, "Adiabatic index of air.", group="Supply and gas")
    R: float = _q(
        287.0, "J/(kg K)", "J/(kg K)", 100.0, 5000.0, "Gas constant of air.", group="Supply and gas"
    )
    # --- restrictions ---------------------------------------------------------------------------
    d1: float = _q(1.0e-3, "m", "mm", 0.05e-3, 5e-3, "Fixed orifice diameter, Table 1.", group="Restrictions")
    d2: float = _q(2.8e-3, "m", "mm", 0.05e-3, 15e-3, "Nozzle diameter, Table 1.", group="Restrictions")
    lc0: float = _q(
        0.095e-3,
        "m",
        "mm",
        0.01e-3,
        1e-3,
        "Baffle-nozzle gap reference at zero current, Table 1 (the gap is lc0 - xc).",
        group="Restrictions",
    )
    nozzle_area: Literal["curtain", "bore_limited"] = Field(
        "curtain",
        description="'curtain': Eq. 3 as printed, the curtain area pi*d2*x1, uncapped (the paper's "
        "fixed-n studies rely on it). 'bore_limited': extension, the vent cannot exceed the nozzle's "
        "bore pi*d2^2/4: curtain and bore in series, 1/A^2 = 1/Ac^2 + 1/Ab^2 (smooth).",
        json_schema_extra={"group": "Restrictions"},
    )
    # --- torque motor (Eq. 1, xc = a0 i^2 + b0 i + c0 written in SI) ---------------------------
    tm_a0: float = _q(
        -2.424e-3,
        "m/A^2",
        "m/A^2",
        -1.0,
        1.0,
        "Torque-motor fit, quadratic term (paper: -2.424e-6 mm/mA^2).",
        group="Torque motor",
    )
    tm_b0: float = _q(
        1.166e-3,
        "m/A",
        "m/A",
        -1.0,
        1.0,
        "Torque-motor fit, linear term (paper: 0.001166 mm/mA).",
        group="Torque motor",
    )
    tm_c0: float = _q(
        1.818e-6,
        "m",
        "mm",
        -1e-3,
        1e-3,
        "Torque-motor fit, constant term (paper: 0.001818 mm).",
        group="Torque motor",
    )
    tau_tm: float = _q(
        0.0,
        "s",
        "ms",
        0.0,
        0.5,
        "Extension: first-order lag of the armature (0 = the paper's static fit).",
        group="Torque motor",
    )
    i_max: float = _q(
        0.1,
        "A",
        "mA",
        1e-3,
        0.1,
        "Largest torque-motor current; the controller's current limit.",
        group="Torque motor",
    )
    # --- chamber (Eqs. 5-7) --------------------------------------------------------------------
    V: float = _q(
        50e-6, "m^3", "mL", 1e-6, 1e-3, "Rodless (control) chamber volume, Table 1.", group="Chamber"
    )
    chamber: ChamberModel = Field(
        "isothermal",
        description="'isothermal': the paper's fixed volume at T2 (Eq. 7). 'adiabatic': the fixed "
        "volume filled adiabatically (exponent k, gas temperature held at T2), the paper's words "
        "'the process is adiabatic'. 'polytropic': extension, volume V + A1*y, exponent n_poly, gas "
        "temperature held at T2.",
        json_schema_extra={"group": "Chamber"},
    )
    n_poly: float = _q(
        1.4,
        "1",
        "1",
        1.0,
        1.7,
        "Polytropic exponent of the 'polytropic' chamber (1.4 = adiabatic).",
        group="Chamber",
    )
    # --- piston and spring (Eq. 9) ---------------------------------------------------------------
    A1: float = _q(
        3674.5e-6, "m^2", "mm^2", 1e-4, 0.05, "Piston area, rodless side, Table 1.", group="Piston and spring"
    )
    A01: float = _q(
        3674.5e-6,
        "m^2",
        "mm^2",
        0.0,
        0.05,
        "Piston area, rod side (vented to p0), Table 1.",
        group="Piston and spring",
    )
    my: float = _q(0.3, "kg", "kg", 0.01, 50.0, "Moving mass. Not given: assumed.", group="Piston and spring")
    ky: float = _q(
        2080.0, "N/m", "kN/m", 0.0, 1e6, "Return spring stiffness, Table 1.", group="Piston and spring"
    )
    preload: float = _q(
        95.264, "N", "N", 0.0, 5000.0, "Spring preload ky*y0, Table 1.", group="Piston and spring"
    )
    By: float = _q(2.0, "N s/m", "N s/m", 0.0, 1e4, "Viscous damping, Table 1.", group="Piston and spring")
    friction: Literal["smooth", "stribeck", "stick_slip"] = Field(
        "smooth",
        description="'smooth': Coulomb friction Fc*tanh(v/v_smooth). 'stribeck': extension, "
        "Coulomb + Stribeck peak Fs decaying with v_stribeck, smoothed the same way. "
        "'stick_slip': the Stribeck law while sliding and a piston that sticks: held at rest "
        "mid-stroke (a hybrid mode) while the net force stays within Fs, entered where the "
        "speed falls below 3 v_smooth.",
        json_schema_extra={"group": "Piston and spring"},
    )
    Fc: float = _q(
        8.25,
        "N",
        "N",
        0.0,
        1000.0,
        "Coulomb friction. Not given: chosen so the breakaway is 26 kPa gauge.",
        group="Piston and spring",
    )
    Fs: float = _q(
        12.0,
        "N",
        "N",
        0.0,
        1000.0,
        "Static (breakaway) friction of the Stribeck law.",
        group="Piston and spring",
    )
    v_stribeck: float = _q(0.01, "m/s", "mm/s", 1e-4, 1.0, "Stribeck velocity.", group="Piston and spring")
    v_smooth: float = _q(
        0.005,
        "m/s",
        "mm/s",
        1e-5,
        1.0,
        "Velocity scale of the smooth sign of the friction.",
        group="Piston and spring",
    )
    # --- linkage (Eq. 10) --------------------------------------------------------------------------
    l1: float = _q(70.6e-3, "m", "mm", 5e-3, 0.5, "Connecting rod length, Table 1.", group="Linkage")
    l2: float = _q(25.3e-3, "m", "mm", 2e-3, 0.3, "Crank length, Table 1.", group="Linkage")
    b0: float = _q(
        13.0 * DEG,
        "rad",
        "deg",
        -80 * DEG,
        80 * DEG,
        "Crank angle to the duct axis, valve closed. Not given: chosen so 62 kPa gauge "
        "holds 80 deg and the rod never locks.",
        group="Linkage",
    )
    g0: float = _q(
        35.09 * DEG,
        "rad",
        "deg",
        0.0,
        85 * DEG,
        "Rod angle to the stroke axis, valve closed. Not given: chosen with b0.",
        group="Linkage",
    )
    stroke: float | None = _q(
        None,
        "m",
        "mm",
        1e-3,
        0.5,
        "Piston stroke; y(90 deg) from the linkage when not set.",
        nullable=True,
        group="Linkage",
    )
    # --- aerodynamic load fit (Eq. 12), F = sum a_i sin(b_i*theta_deg + c_i) -----------------------
    a1: float = _q(54.9, "N", "N", -1e4, 1e4, "Load fit amplitude 1.", group="Aerodynamic load")
    b1: float = _q(
        0.03511,
        "1/deg",
        "1/deg",
        -10.0,
        10.0,
        "Load fit frequency 1 (theta in deg).",
        group="Aerodynamic load",
    )
    c1: float = _q(-0.2753, "rad", "rad", -10.0, 10.0, "Load fit phase 1.", group="Aerodynamic load")
    a2: float = _q(7.865, "N", "N", -1e4, 1e4, "Load fit amplitude 2.", group="Aerodynamic load")
    b2: float = _q(
        0.0946,
        "1/deg",
        "1/deg",
        -10.0,
        10.0,
        "Load fit frequency 2 (theta in deg).",
        group="Aerodynamic load",
    )
    c2: float = _q(1.458, "rad", "rad", -10.0, 10.0, "Load fit phase 2.", group="Aerodynamic load")
    a3: float = _q(0.8748, "N", "N", -1e4, 1e4, "Load fit amplitude 3.", group="Aerodynamic load")
    b3: float = _q(
        0.3466,
        "1/deg",
        "1/deg",
        -10.0,
        10.0,
        "Load fit frequency 3 (theta in deg).",
        group="Aerodynamic load",
    )
    c3: float = _q(-1.424, "rad", "rad", -10.0, 10.0, "Load fit phase 3.", group="Aerodynamic load")
    load_model: Literal["angle_dependent", "held_at_target"] = Field(
        "angle_dependent",
        description="The load in the dynamics. 'angle_dependent': Eq. 12's F(theta) at every instant "
        "(both presets). 'held_at_target': F(theta_target) through the run, the paper's 'compensated "
        "in advance' reading of its dynamic study (the scenario's target; kinds without a target use "
        "its target field too). Static curves always use F(theta).",
        json_schema_extra={"group": "Aerodynamic load"},
    )
    load_scale: float = _q(
        1.0,
        "1",
        "1",
        0.0,
        10.0,
        "Multiplies the aerodynamic load (0 = no air flow, cold test).",
        group="Aerodynamic load",
    )

    # --- construction helpers ----------------------------------------------------------------------
    @classmethod
    def preset(cls, name: str = "paper", **overrides: Any) -> ServoParams:
        """A named preset (``paper`` or ``physical``) with validated overrides (SI or unit strings)."""
        try:
            base = PRESETS[name]
        except KeyError:
            raise ValueError(f"preset = {name!r} is not known; allowed: {', '.join(PRESETS)}") from None
        return cls(**{**base, **overrides})

    @classmethod
    def with_values(cls, base: ServoParams, **overrides: Any) -> ServoParams:
        """``base`` with ``overrides`` validated (unit strings accepted)."""
        return cls(**{**base.model_dump(exclude_unset=False), **overrides})

    # --- derived quantities: the one place each is computed ---------------------------------------
    @property
    def T_supply(self) -> float:
        """Supply temperature: T0, or T2 when T0 is not set."""
        return self.T2 if self.T0 is None else self.T0

    @property
    def n(self) -> float:
        """Throttling area ratio, Eq. 13: ``n = (pi/4 d1^2) / (pi d2 lc0)``."""
        return self.d1**2 / (4.0 * self.d2 * self.lc0)

    @property
    def y0(self) -> float:
        """Spring pre-compression ``preload / ky`` (m); infinite for a constant-force spring."""
        return self.preload / self.ky if self.ky > 0 else math.inf

    @property
    def stroke_eff(self) -> float:
        """The stroke: ``stroke`` if set, else y(90 deg) of the linkage (Eq. 10)."""
        if self.stroke is not None:
            return self.stroke
        from .linkage import stroke_of

        return float(stroke_of(math.pi / 2, self.l1, self.l2, self.b0, self.g0))

    @property
    def theta_max(self) -> float:
        """Largest plate opening (rad): 90 deg, or less if a set stroke ends earlier."""
        if self.stroke is None:
            return math.pi / 2
        from .linkage import theta_of_y

        return float(theta_of_y(self.stroke, self))

    @property
    def breakaway_pressure(self) -> float:
        """Chamber pressure (Pa abs) at which the piston leaves its closed stop.

        ``(p0*A01 + ky*y0 + F(0) + F_static) / A1``: the preload, the load at 0 deg and the
        static friction (Fc, or Fs for the Stribeck law) must be overcome.
        """
        from .aero import load_force

        f_static = self.Fc if self.friction == "smooth" else self.Fs
        return (self.p0 * self.A01 + self.preload + float(load_force(0.0, self)) + f_static) / self.A1

    @property
    def breakaway_pressure_no_load(self) -> float:
        """The paper's starting pressure: preload over area, ``p0 + ky*y0/A1`` (Pa abs)."""
        return self.p0 * self.A01 / self.A1 + self.preload / self.A1

    def with_n(self, n: float) -> ServoParams:
        """The same parameters with the throttling ratio ``n`` set by scaling d2 (d1 fixed)."""
        return ServoParams.with_values(self, d2=self.d1**2 / (4.0 * n * self.lc0))


PRESETS: dict[str, dict[str, Any]] = {
    "paper": {},
    "physical": {
        "nozzle_area": "bore_limited",
        "chamber": "polytropic",
        "friction": "stick_slip",
        "v_smooth": 5e-4,
        "tau_tm": 0.005,
    },
}

PRESET_DESCRIPTIONS: dict[str, str] = {
    "paper": "The paper's model (Eq. 3's uncapped curtain area, isothermal fixed 50 mL chamber, "
    "static torque motor, smooth Coulomb friction), calibrated to its 0.632 s baseline.",
    "physical": "Extensions on: nozzle vent limited by its bore, chamber volume grows with the "
    "stroke (polytropic, exponent 1.4, temperature held), Stribeck friction that sticks (12 N "
    "breakaway, a hybrid stuck mode, the sign smoothed over 0.5 mm/s while sliding), "
    "5 ms armature lag.",
}


def _is_table(ann: Any) -> bool:
    origin = typing.get_origin(ann)
    if origin in (typing.Union, types.UnionType):
        return any(_is_table(a) for a in typing.get_args(ann))
    return origin is list


def parameter_table(model: type[BaseModel] = ServoParams) -> list[dict[str, Any]]:
    """Every field with its default (SI and display), units, range and description. A field that
    holds a table (a list: the controller's gain schedule) has no row: it is not one value."""
    rows = []
    defaults = model()
    for name, f in model.model_fields.items():
        if _is_table(f.annotation):
            continue
        meta = field_meta(model, name)
        value = getattr(defaults, name)
        row: dict[str, Any] = {"name": name, "default": value, "description": f.description}
        group = field_group(model, name)
        if group is not None:
            row["group"] = group
        if meta:
            row.update(meta)
            row["display_scale"], row["display_offset"] = display_conversion(
                meta["unit"], meta["display_unit"]
            )
            if isinstance(value, (int, float)):
                row["default_display"] = _disp(value, meta["unit"], meta["display_unit"])
        else:
            ann = f.annotation
            row["choices"] = list(getattr(ann, "__args__", ()))
        rows.append(row)
    return rows


def _check_groups() -> None:
    """Every parameter is shown under one of :data:`GROUPS` (checked at import)."""
    for name in ServoParams.model_fields:
        group = field_group(ServoParams, name)
        if group not in GROUPS:
            raise RuntimeError(f"ServoParams.{name} has group {group!r}; allowed: {', '.join(GROUPS)}")


_check_groups()
