"""Inputs that change during a run: parameter steps and ramps, and inputs set between calls.

One mechanism serves all three:

* a scenario's ``changes``, each ``{"param", "at", "until"?, "to"}``: from ``at`` the parameter is
  ``to`` (a step), or, with ``until``, it moves linearly from the value it had at ``at`` to ``to``
  at ``until`` and stays there (a ramp). ``d1`` to 60 % of its 1 mm from t = 1 s is
  ``{"param": "d1", "at": 1, "to": "0.6 mm"}``;
* a scenario's ``faults`` (:mod:`model.faults`): each becomes rows of the same schedule, over
  the parameters above or over the faults' own plant inputs (:data:`model.faults.HEALTHY`: a
  leak diameter, a sensor bias, a stuck flag), which a healthy run holds at their healthy values;
* an input set from outside between calls (a co-simulation driving
  :func:`model.system.advance` in steps): :func:`model.system.set_inputs` turns it into a step
  change at the present time, replacing that input's earlier changes.

What can change: every numeric parameter of :class:`~model.params.ServoParams` except the
linkage's geometry (``l1``, ``l2``, ``b0``, ``g0``, ``stroke``: the run's tables of the linkage
inverse are built from it), and the scenario's ``current`` (of a ``current_step``). A change acts
on the plant: the controller's feed-forward table and the target's feed-forward current stay
those of the parameters the run started with.

Both paths apply the same :class:`Schedule`. A change's onset (and a ramp's end) is a time event
of the run: the step that crosses it is computed with the values in effect before it, the state
at the onset is taken from that step's dense output (as at an end-stop event) and the integration
restarts there with the new values. So a run is identical to the unchanged run up to the onset;
letting the step land on the onset instead (as it does on ``t_step``) would have changed the
steps before it. The scipy path copies the parameters with ``model_copy(update=...)``
(:func:`model.system.context_at`); the compiled path applies a table of rows (slot, t0, t1, v0,
v1) to a work copy of its parameter vector, and only when the table is not empty, so a run
without changes costs nothing and gives the numbers it gave before the mechanism existed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, model_validator

from .faults import HEALTHY, fault_changes
from .params import ServoParams, check_physical, field_meta
from .units import UnitError, to_si

GEOMETRY = ("l1", "l2", "b0", "g0", "stroke")  # the linkage tables are built from these
SCENARIO_INPUTS = ("current",)  # inputs of the scenario that may change


def _numeric(name: str) -> bool:
    return bool(field_meta(ServoParams, name))


CHANGEABLE: tuple[str, ...] = (
    tuple(n for n in ServoParams.model_fields if _numeric(n) and n not in GEOMETRY) + SCENARIO_INPUTS
)


def _owner(name: str) -> type[BaseModel]:
    if name in SCENARIO_INPUTS:
        from .scenario import Scenario

        return Scenario
    return ServoParams


class Change(BaseModel):
    """One change of a parameter or input during a run (SI, or strings with units)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    param: str = Field(description="The parameter (a ServoParams field) or input ('current') that changes.")
    at: float = Field(ge=0.0, le=3600.0, description="Onset time (s).")
    until: float | None = Field(
        None, ge=0.0, le=3600.0, description="End of a ramp (s); none for a step at 'at'."
    )
    to: float = Field(description="The value from 'at' (a step) or reached at 'until' (a ramp).")

    @model_validator(mode="before")
    @classmethod
    def _parse(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        out = dict(data)
        name = out.get("param")
        if name not in CHANGEABLE:
            why = " (the linkage's geometry cannot change during a run)" if name in GEOMETRY else ""
            raise ValueError(f"param = {name!r} cannot change{why}; allowed: {', '.join(CHANGEABLE)}")
        for key in ("at", "until"):
            if isinstance(out.get(key), str):
                out[key] = _si(key, out[key], "s")
        if "to" in out:
            meta = field_meta(_owner(name), name)
            value = _si("to", out["to"], meta["unit"])
            out["to"] = check_physical(_owner(name), name, value, parse=False)
        return out

    @model_validator(mode="after")
    def _check(self) -> Change:
        if self.until is not None and self.until <= self.at:
            raise ValueError(f"until = {self.until:g} s must come after at = {self.at:g} s")
        return self

    @property
    def end(self) -> float:
        return self.at if self.until is None else self.until


def _si(name: str, v: Any, unit: str) -> float:
    try:
        out = float(to_si(v, unit))
    except (UnitError, TypeError, ValueError) as exc:
        raise ValueError(f"{name}: {exc}") from None
    if not math.isfinite(out):
        raise ValueError(f"{name} = {v!r} is not a finite number")
    return out


def check_changes(changes: list[Change]) -> None:
    """The changes of one parameter must not overlap: each starts once the one before has ended."""
    last: dict[str, Change] = {}
    for c in sorted(changes, key=lambda c: c.at):
        prev = last.get(c.param)
        if prev is not None and (c.at < prev.end or c.at == prev.at):
            raise ValueError(
                f"changes of {c.param} overlap: one at {prev.at:g} s (to {prev.end:g} s), one at {c.at:g} s"
            )
        last[c.param] = c


@dataclass(frozen=True)
class Row:
    """A change as both paths apply it: ``name`` from v0 at t0 to v1 at t1 (t1 = t0: a step)."""

    name: str
    t0: float
    t1: float
    v0: float
    v1: float

    def value(self, t: float) -> float:
        if self.t1 > self.t0:
            s = min(max((t - self.t0) / (self.t1 - self.t0), 0.0), 1.0)
            return self.v0 + (self.v1 - self.v0) * s
        return self.v1


@dataclass(frozen=True)
class Schedule:
    """The rows of a run's changes, by onset, and its time events (onsets and ramp ends)."""

    rows: tuple[Row, ...] = ()
    breaks: tuple[float, ...] = ()

    def values_at(self, t: float, t_seg: float) -> dict[str, float]:
        """The changed values at time t in the segment that began at ``t_seg``: the rows whose
        onset has been passed (t0 <= t_seg), a later row of a name overriding an earlier one."""
        out: dict[str, float] = {}
        for r in self.rows:
            if r.t0 <= t_seg:
                out[r.name] = r.value(t)
        return out

    @property
    def ramps(self) -> bool:
        return any(r.t1 > r.t0 for r in self.rows)


def _base(name: str, p: ServoParams, sc: Any) -> float:
    if name in HEALTHY:
        return HEALTHY[name]
    if name in SCENARIO_INPUTS:
        v = getattr(sc, name)
        return math.nan if v is None else float(v)
    if name == "T0":
        return float(p.T_supply)  # T0 unset follows T2
    return float(getattr(p, name))


def schedule(p: ServoParams, sc: Any) -> Schedule:
    """The :class:`Schedule` of a scenario's changes and faults (:mod:`model.faults`) over the
    base parameters ``p``: the changes first, then the faults' rows, in onset order. A fault's
    size is read against the base (healthy) parameters; a drift ramps from the value in effect
    at its onset at its rate."""
    faults = getattr(sc, "faults", None) or []
    if not sc.changes and not faults:
        return Schedule()
    items: list[tuple[str, float, float, float | None, float | None]] = [
        (c.param, c.at, c.end, c.to, None) for c in sc.changes
    ]
    items += fault_changes(faults, p)
    now: dict[str, float] = {}
    rows = []
    for name, at, end, to, rate in sorted(items, key=lambda r: r[1]):
        v0 = now.get(name, _base(name, p, sc))
        v1 = v0 + rate * (end - at) if rate is not None else float(to)  # type: ignore[arg-type]
        rows.append(Row(name, at, end, v0, v1))
        now[name] = v1
    breaks = sorted({r.t0 for r in rows} | {r.t1 for r in rows})
    return Schedule(tuple(rows), tuple(breaks))
