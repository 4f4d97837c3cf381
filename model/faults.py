"""Faults: a scenario's list of things that go wrong during a run, each with a size and an onset.

A fault is written ``kind=size@T`` (a step at T s) or ``kind=size@T1~T2`` (a ramp from T1 to
T2), or as an object ``{"kind", "size", "at", "until"}``:

=================  ==================================================  ============================
kind               what it changes                                     size
=================  ==================================================  ============================
``orifice_clog``   the fixed orifice's effective diameter d1            remaining fraction (``0.6``)
                                                                        or a diameter (``0.6mm``)
``chamber_leak``   adds an orifice from the chamber to ambient          its diameter (``0.3mm``)
                   (Eq. 2's flow law, C1)
``nozzle_block``   the nozzle's effective diameter d2                   remaining fraction
``spring_weak``    the spring force ky (y + y0), preload included       remaining fraction (0: broken)
``piston_drag``    the friction forces (Fc, Fs)                         factor (``3``)
``supply_drop``    the supply pressure p1                               a new pressure (``150kPa``)
                                                                        or a drop (``-30kPa``)
``motor_stuck``    the armature: frozen at its position at the onset    none
``sensor_bias``    the angle the controller sees                        a bias (``3deg``) or a drift
                                                                        (``0.5deg/s``)
=================  ==================================================  ============================

Each fault becomes rows of the run's schedule of changes (:mod:`model.inputs`), so both paths
apply it the same way and a run is identical to the healthy one up to the onset. Five faults move
parameters of :class:`~model.params.ServoParams` (d1, d2, ky with the preload, Fc with Fs, p1);
three move the plant inputs of :data:`HEALTHY` (a leak diameter, a sensor bias, a stuck flag),
which a healthy run holds at their healthy values. The controller and its feed-forward do not
know about a fault: they are computed from the parameters the run started with.

A drift (``0.5deg/s``) is a ramp of the bias: from 0 at T at the given rate until :data:`HORIZON`
(``@T``), or until T2 (``@T1~T2``), where it stays.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, ClassVar, Literal, get_args

from pydantic import BaseModel, ConfigDict, Field, model_validator

from .params import DEG, ServoParams, field_meta, range_text
from .units import UnitError, to_si

FaultKind = Literal[
    "orifice_clog",
    "chamber_leak",
    "nozzle_block",
    "spring_weak",
    "piston_drag",
    "supply_drop",
    "motor_stuck",
    "sensor_bias",
]
FAULT_KINDS: tuple[str, ...] = get_args(FaultKind)
FAULT_DESCRIPTIONS: dict[str, str] = {
    "orifice_clog": "the fixed orifice's effective diameter d1: a remaining fraction (0.6) or a "
    "diameter (0.6mm)",
    "chamber_leak": "an orifice from the chamber to ambient (the same flow law, C1): its diameter (0.3mm)",
    "nozzle_block": "the nozzle's effective diameter d2: a remaining fraction (0.5)",
    "spring_weak": "the spring force ky (y + y0), preload included: a remaining fraction (0 = broken)",
    "piston_drag": "the friction forces Fc and Fs: a factor (3)",
    "supply_drop": "the supply pressure p1: a new pressure (150kPa) or a drop (-30kPa)",
    "motor_stuck": "the torque motor's armature, frozen at its position at the onset: no size",
    "sensor_bias": "the angle the controller sees: a bias (3deg) or a drift (0.5deg/s)",
}

# The plant inputs that only faults move, and their healthy values (a healthy run holds these).
HEALTHY: dict[str, float] = {"leak_d": 0.0, "sensor_bias": 0.0, "motor_stuck": 0.0}
HORIZON = 3600.0  # s, where a drift of the sensor with a step onset ends (the longest run)
LEAK_MAX: float = field_meta(ServoParams, "d1")["maximum"]  # m, the largest leak (or clog) diameter
FACTOR_MAX = 100.0  # the largest friction factor
BIAS_MAX = 30.0 * DEG  # rad, the largest sensor bias
DRIFT_MAX = 5.0 * DEG  # rad/s, the largest sensor drift
_FRACTION_MIN_NOZZLE = 1e-3  # the nozzle cannot close entirely: its bore is a vent of the law


@dataclass(frozen=True)
class FaultInputs:
    """The plant inputs of :data:`HEALTHY` in effect (the reference path's copy; the compiled
    path keeps them in slots of its parameter vector)."""

    leak_d: float = 0.0  # m, the leak's diameter
    sensor_bias: float = 0.0  # rad, added to the angle the controller sees
    motor_stuck: float = 0.0  # 1: the armature is frozen


HEALTHY_INPUTS = FaultInputs()  # a healthy run's


_COMPACT = re.compile(r"^\s*([A-Za-z_]+)\s*(?:=\s*([^@]+?))?\s*(?:@\s*([^~]+?)\s*(?:~\s*(.+?))?)?\s*$")


def parse_compact(text: str) -> dict[str, Any]:
    """``kind=size@T`` or ``kind=size@T1~T2`` (``@T`` optional: from 0) as a fault's fields.

    >>> parse_compact("chamber_leak=0.3mm@1s")
    {'kind': 'chamber_leak', 'size': '0.3mm', 'at': '1s'}
    >>> parse_compact("motor_stuck@2~3")
    {'kind': 'motor_stuck', 'at': '2', 'until': '3'}
    """
    m = _COMPACT.match(text)
    if m is None:
        raise ValueError(
            f"fault {text!r}: write kind=size@T or kind=size@T1~T2 (kinds: {', '.join(FAULT_KINDS)})"
        )
    kind, size, at, until = m.groups()
    out: dict[str, Any] = {"kind": kind}
    if size is not None:
        out["size"] = size
    if at is not None:
        out["at"] = at
    if until is not None:
        out["until"] = until
    return out


def _plain_number(v: Any) -> float | None:
    """v as a plain number (a number, or a string that is only a number), else None."""
    if isinstance(v, bool):
        return None
    if isinstance(v, (int, float)):
        return float(v)
    if isinstance(v, str):
        try:
            return float(v.strip())
        except ValueError:
            return None
    return None


def _si(kind: str, what: str, v: Any, unit: str) -> float:
    try:
        out = float(to_si(v, unit))
    except (UnitError, TypeError, ValueError) as exc:
        raise ValueError(f"{kind}: {what} {v!r}: {exc}") from None
    if not math.isfinite(out):
        raise ValueError(f"{kind}: {what} = {v!r} is not a finite number")
    return out


def _in(kind: str, what: str, v: float, lo: float, hi: float, unit: str, display: str | None = None) -> float:
    if not lo <= v <= hi:
        shown = range_text(v, v, unit, display).split(" .. ")[0]
        shown = shown if unit == "1" else f"{shown} {display or unit}"
        rng = range_text(lo, hi, unit, display).removesuffix(" 1")
        raise ValueError(f"{kind}: {what} = {shown} is outside the allowed range {rng}")
    return v


class Fault(BaseModel):
    """One fault of a scenario: its kind, its size (see the module's table) and its onset."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    COMPACT_TEXT: ClassVar[bool] = True  # also written as one string, 'kind=size@T' (parse_compact)

    kind: FaultKind = Field(
        description="What goes wrong: " + "; ".join(f"{k}: {d}" for k, d in FAULT_DESCRIPTIONS.items())
    )
    size: float | str | None = Field(
        None, description="The fault's size (a number or a string with a unit); none for motor_stuck."
    )
    at: float = Field(
        0.0, ge=0.0, le=HORIZON, description="Onset (s): a step at 'at', or the start of a ramp."
    )
    until: float | None = Field(None, ge=0.0, le=HORIZON, description="End of a ramp (s); none for a step.")

    @model_validator(mode="before")
    @classmethod
    def _parse(cls, data: Any) -> Any:
        if isinstance(data, str):
            data = parse_compact(data)
        if not isinstance(data, dict):
            return data
        out = dict(data)
        kind = out.get("kind")
        if kind not in FAULT_KINDS:
            raise ValueError(f"fault kind = {kind!r} is not known; allowed: {', '.join(FAULT_KINDS)}")
        for key in ("at", "until"):
            if isinstance(out.get(key), str):
                out[key] = _si(kind, key, out[key], "s")
        return out

    @model_validator(mode="after")
    def _check(self) -> Fault:
        if self.until is not None and self.until <= self.at:
            raise ValueError(f"{self.kind}: until = {self.until:g} s must come after at = {self.at:g} s")
        self.effect()  # the size is read once here, so that a bad one fails at validation
        return self

    @property
    def end(self) -> float:
        return self.at if self.until is None else self.until

    def effect(self) -> tuple[str, float]:
        """The fault's size read: ``(form, value)``, form one of ``fraction``, ``diameter``,
        ``factor``, ``pressure``, ``drop``, ``bias``, ``drift``, ``stuck`` (SI values)."""
        k, s = self.kind, self.size
        if k == "motor_stuck":
            if s is not None:
                raise ValueError(f"motor_stuck takes no size (got {s!r})")
            if self.until is not None:
                raise ValueError("motor_stuck is a step (@T): the armature sticks at once, no ramp")
            return "stuck", 1.0
        if s is None:
            raise ValueError(f"{k} needs a size: {FAULT_DESCRIPTIONS[k]}")
        plain = _plain_number(s)
        if k in ("orifice_clog", "nozzle_block", "spring_weak"):
            if plain is None and k == "orifice_clog":
                d = _si(k, "size", s, "m")
                return "diameter", _in(k, "diameter", d, 0.0, LEAK_MAX, "m", "mm")
            if plain is None:
                raise ValueError(f"{k}: size = {s!r} must be a remaining fraction (a number 0 .. 1)")
            lo = _FRACTION_MIN_NOZZLE if k == "nozzle_block" else 0.0
            return "fraction", _in(k, "remaining fraction", plain, lo, 1.0, "1")
        if k == "chamber_leak":
            d = _si(k, "diameter", s, "m")
            return "diameter", _in(k, "diameter", d, 0.0, LEAK_MAX, "m", "mm")
        if k == "piston_drag":
            if plain is None:
                raise ValueError(f"piston_drag: size = {s!r} must be a factor (a number 0 .. {FACTOR_MAX:g})")
            return "factor", _in(k, "factor", plain, 0.0, FACTOR_MAX, "1")
        if k == "supply_drop":
            pa = _si(k, "pressure", s, "Pa")
            return ("drop", pa) if pa < 0 else ("pressure", pa)
        return _sensor(s)


def _sensor(s: Any) -> tuple[str, float]:
    try:
        return "bias", _in(
            "sensor_bias", "bias", _si("sensor_bias", "bias", s, "rad"), -0.5, 0.5, "rad", "deg"
        )
    except ValueError as exc:
        if "outside" in str(exc):
            raise
    rate = _si("sensor_bias", "size (a bias in deg, or a drift in deg/s)", s, "rad/s")
    return "drift", _in("sensor_bias", "drift", rate, -DRIFT_MAX, DRIFT_MAX, "rad/s", "deg/s")


# --- a fault as rows of the schedule ------------------------------------------------------------
def targets(fault: Fault, p: Any) -> list[tuple[str, float, float | None]]:
    """What ``fault`` sets over the healthy parameters ``p``: ``(name, value, rate)`` per slot it
    moves; ``rate`` for a drift (rad/s), else None."""
    form, v = fault.effect()
    k = fault.kind
    if k == "orifice_clog":
        return [("d1", v if form == "diameter" else p.d1 * v, None)]
    if k == "nozzle_block":
        return [("d2", p.d2 * v, None)]
    if k == "spring_weak":
        return [("ky", p.ky * v, None), ("preload", p.preload * v, None)]
    if k == "piston_drag":
        return [("Fc", p.Fc * v, None), ("Fs", p.Fs * v, None)]
    if k == "supply_drop":
        return [("p1", p.p1 + v if form == "drop" else v, None)]
    if k == "chamber_leak":
        return [("leak_d", v, None)]
    if k == "motor_stuck":
        return [("motor_stuck", 1.0, None)]
    if form == "drift":
        return [("sensor_bias", 0.0, v)]
    return [("sensor_bias", v, None)]


def check_targets(fault: Fault, p: Any) -> None:
    """A fault whose result leaves the parameter's physical range is refused, naming the fault
    (a supply below ambient, a friction beyond its largest value)."""
    for name, value, _rate in targets(fault, p):
        if name not in ServoParams.model_fields:
            continue
        meta = field_meta(ServoParams, name)
        lo, hi = meta.get("minimum"), meta.get("maximum")
        lo = 0.0 if name in ("d1", "d2") else lo  # a clogged restriction narrows below any built one
        if name == "p1":
            lo = p.p0
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            unit, display = meta["unit"], meta["display_unit"]
            shown = range_text(value, value, unit, display).split(" .. ")[0]
            raise ValueError(
                f"{fault.kind}: {name} would be {shown} {display}, outside the allowed range "
                f"{range_text(lo, hi, unit, display)}"
            )


def fault_changes(faults: list[Fault], p: Any) -> list[tuple[str, float, float, float | None, float | None]]:
    """The faults as change rows ``(name, at, until, to, rate)``: a step (until = at) to ``to``, a
    ramp to ``to`` at until, or a drift (``rate``: the bias grows at that rate from at to until,
    or to :data:`HORIZON`)."""
    out: list[tuple[str, float, float, float | None, float | None]] = []
    for f in faults:
        for name, value, rate in targets(f, p):
            if rate is not None:
                end = HORIZON if f.until is None else f.until
                end = max(end, f.at + 1e-9)
                out.append((name, f.at, end, None, rate))
            else:
                out.append((name, f.at, f.end, value, None))
    return out


def check_faults(faults: list[Fault]) -> None:
    """Two faults of one kind must not overlap in time: each starts once the one before has ended."""
    last: dict[str, Fault] = {}
    for f in sorted(faults, key=lambda f: f.at):
        prev = last.get(f.kind)
        if prev is not None and (f.at < prev.end or f.at == prev.at):
            raise ValueError(
                f"faults {f.kind} overlap: one at {prev.at:g} s (to {prev.end:g} s), one at {f.at:g} s"
            )
        last[f.kind] = f
