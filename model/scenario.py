"""What a simulation does: the scenario, its input profile, the controller and the solver settings.

Every physical value accepts an SI number or a string with a unit (``"80 deg"``, ``"18 mA"``).

Kinds
-----
``Scenario.kind`` is one of :data:`model.kinds.ScenarioKind`; each kind's command law, its flags
(closed loop, time dependent, uses ``target``) and the fields it requires are the table
:data:`model.kinds.LAWS` (``feedforward_step``: the paper's open-loop step to the feed-forward of
``target``; ``angle_step``: closed loop on the angle; ``current_step``: open loop to ``current``;
``profile``: a current or setpoint ramp, sine or table). ``Scenario.law`` is the scenario's row.

The default controller (PD with feed-forward, Kp = 2 mA/deg, Kd = 0.115 mA/(deg/s), Ki = 0) is
the one MODEL_SPEC.md's calibration names; the paper gives no feedback law.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from pydantic import Field, ValidationError, field_validator, model_validator

from .faults import FAULT_KINDS, Fault, check_faults
from .inputs import Change, check_changes
from .kinds import Law, ProfileOf, ProfileShape, ScenarioKind, law_for, required_fields
from .params import DEG, ServoParams, _Physical, _q, _range_text, error_line, field_meta
from .units import UnitError, to_si

SolverMethod = Literal["Rodas4", "LSODA", "Radau", "BDF", "RK45", "DOP853"]
COMPILED_METHOD = "Rodas4"  # the compiled path (model.compiled); the others are scipy's
StartKind = Literal["unpressurised", "equilibrium"]
I_MAX_LIMIT: float = field_meta(ServoParams, "i_max")["maximum"]  # A, a current profile's ceiling
P2_MIN: float = field_meta(ServoParams, "p0")["minimum"]  # Pa, a p2 profile's floor (the lowest ambient)
P2_MAX: float = field_meta(ServoParams, "p1")["maximum"]  # Pa, a p2 profile's ceiling (the highest supply)
# per profile.of: the SI unit, the allowed range, its text, and the display (scale, unit)
_PROFILE_UNITS: dict[str, tuple[str, tuple[float, float], str, tuple[float, str]]] = {
    "current": ("A", (0.0, I_MAX_LIMIT), f"0 .. {I_MAX_LIMIT * 1e3:g} mA (the largest i_max)", (1e3, "mA")),
    "setpoint": ("rad", (0.0, math.pi / 2), "0 .. 90 deg", (1.0 / DEG, "deg")),
    "p2": (
        "Pa",
        (P2_MIN, P2_MAX),
        f"{P2_MIN / 1e3:g} .. {P2_MAX / 1e3:g} kPa (absolute: the lowest p0 .. the highest p1)",
        (1e-3, "kPa"),
    ),
}


# the gains' SI unit, display unit and range: one home for the scalar gains and a schedule's rows
_GAINS: dict[str, tuple[str, str, float, float]] = {
    "kp": ("A/rad", "mA/deg", 0.0, 100.0),
    "ki": ("A/(rad*s)", "mA/(deg*s)", 0.0, 1000.0),
    "kd": ("A*s/rad", "mA*s/deg", 0.0, 10.0),
}
GAIN_NAMES = tuple(_GAINS)
SCHEDULE_ROWS = (2, 64)  # a gain schedule's least and largest number of rows


def _gain(name: str, default: Any, description: str) -> Any:
    unit, display, lo, hi = _GAINS[name]
    return _q(default, unit, display, lo, hi, description)


class GainRow(_Physical):
    """One row of a gain schedule: the gains (SI, or strings with units) that act at a setpoint."""

    setpoint: float = _q(..., "rad", "deg", 0.0, math.pi / 2, "The setpoint of this row (rad or '60 deg').")
    kp: float = _gain("kp", 0.0, "Proportional gain at the setpoint.")
    ki: float = _gain("ki", 0.0, "Integral gain at the setpoint (default 0).")
    kd: float = _gain("kd", 0.0, "Derivative gain at the setpoint.")


class Controller(_Physical):
    """PID gains on the plate angle error (SI: A/rad, A/(rad s), A s/rad) and the feed-forward.

    Gain schedule. With ``schedule`` (rows of setpoint, kp, ki, kd; at least 2, setpoints strictly
    increasing) the gains at any moment are those of the schedule, linear in the *current
    setpoint* between its rows and held at the end rows outside them; the scalar ``kp``, ``ki``,
    ``kd`` are then ignored. The schedule is on the setpoint, not on the measured angle: the gains
    change only when the setpoint does, so the loop stays linear (time-invariant gains) between
    setpoint changes, and a step's gains are those tuned for its target (:func:`model.tune.schedule`).
    The integral term is ``ki(setpoint) * xi``: a ramp of the setpoint scales the integral already
    gathered. The schedule is fixed for the run (a run's changes, :mod:`model.inputs`, do not
    reach the controller). :meth:`gains` is the one rule both solver paths follow.
    """

    kp: float = _gain("kp", 2e-3 / DEG, "Proportional gain (default 2 mA/deg).")
    ki: float = _gain(
        "ki", 0.0, "Integral gain (default 0: PD). The integrator is clamped while the current saturates."
    )
    kd: float = _gain(
        "kd", 0.115e-3 / DEG, "Derivative gain on the measured angle (default 0.115 mA/(deg/s))."
    )
    feedforward: bool = Field(True, description="Add the static feed-forward current of the setpoint.")
    schedule: list[GainRow] | None = Field(
        None,
        description="A gain schedule: rows {setpoint, kp, ki, kd} (SI or strings with units), "
        f"{SCHEDULE_ROWS[0]} .. {SCHEDULE_ROWS[1]} rows, setpoints strictly increasing. The gains are "
        "linear in the current setpoint between the rows and held at the end rows outside them; "
        "kp, ki and kd are then ignored. None (default): the scalar gains.",
    )

    @field_validator("schedule", mode="before")
    @classmethod
    def _rows(cls, v: Any) -> Any:
        """Each row read on its own, so that an error names the row: ``schedule[1].kp = ...``."""
        if v is None:
            return v
        if not isinstance(v, (list, tuple)):
            raise ValueError(f"schedule = {_short(v)} is not a list of rows {{setpoint, kp, ki, kd}}")
        lo, hi = SCHEDULE_ROWS
        if not lo <= len(v) <= hi:
            raise ValueError(
                f"schedule has {len(v)} row{'s' * (len(v) != 1)}; allowed range {lo} .. {hi} rows "
                "(setpoint, kp, ki, kd)"
            )
        rows = []
        for j, row in enumerate(v):
            if isinstance(row, GainRow):
                rows.append(row)
                continue
            if not isinstance(row, dict):
                raise ValueError(f"schedule[{j}] = {_short(row)} is not a row {{setpoint, kp, ki, kd}}")
            try:
                rows.append(GainRow.model_validate(row))
            except ValidationError as exc:
                raise ValueError(f"schedule[{j}].{error_line(exc)}") from None
        for j in range(1, len(rows)):
            a, b = rows[j - 1].setpoint, rows[j].setpoint
            if not b > a:
                raise ValueError(
                    f"schedule[{j}].setpoint = {b / DEG:g} deg is not above schedule[{j - 1}].setpoint "
                    f"= {a / DEG:g} deg: the setpoints must increase strictly (allowed range 0 .. 90 deg)"
                )
        return rows

    def table(self) -> np.ndarray:
        """The schedule as an array of shape (4, n): setpoints, kp, ki, kd (SI)."""
        assert self.schedule is not None
        return np.array([[getattr(r, k) for r in self.schedule] for k in ("setpoint", *GAIN_NAMES)])

    def gains(self, setpoint: Any) -> tuple[Any, Any, Any]:
        """(kp, ki, kd) at the setpoint(s): the scalar gains, or the schedule's (see the class).

        >>> c = Controller(schedule=[{"setpoint": "40 deg", "kp": 1.0}, {"setpoint": "80 deg", "kp": 3.0}])
        >>> [round(float(c.gains(th * DEG)[0]), 9) for th in (20, 60, 90)]
        [1.0, 2.0, 3.0]
        """
        if self.schedule is None:
            return self.kp, self.ki, self.kd
        sp, kp, ki, kd = self.table()
        return np.interp(setpoint, sp, kp), np.interp(setpoint, sp, ki), np.interp(setpoint, sp, kd)

    def at(self, setpoint: float) -> Controller:
        """The controller with the scalar gains in effect at one setpoint (rad) and no schedule."""
        if self.schedule is None:
            return self
        kp, ki, kd = (float(g) for g in self.gains(float(setpoint)))
        return self.model_copy(update={"kp": kp, "ki": ki, "kd": kd, "schedule": None})


def _short(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


class Solver(_Physical):
    """Integrator settings. ``atol`` maps state names (p2, y, v, xi, i) to absolute tolerances."""

    method: SolverMethod = Field(
        "Rodas4",
        description="'Rodas4' (default): the compiled path, a RODAS4 Rosenbrock integrator over "
        "numba twins of the model (model.compiled), about a millisecond a run. The others step "
        "scipy.integrate's integrators over the reference right-hand side; the system is stiff "
        "(use LSODA, Radau or BDF there).",
    )
    rtol: float = _q(1e-6, "1", "1", 1e-12, 1e-2, "Relative tolerance.")
    atol: dict[str, float] = Field(
        default_factory=lambda: {"p2": 1.0, "y": 1e-7, "v": 1e-6, "xi": 1e-6, "i": 1e-7},
        description="Absolute tolerances per state: p2 (Pa), y (m), v (m/s), xi (rad s), i (A).",
    )
    max_step: float | None = _q(None, "s", "s", 1e-6, 100.0, "Largest step (none by default).", nullable=True)
    max_wall_time: float | None = _q(
        None, "s", "s", 0.01, 3600.0, "Stop with an error past this wall-clock time.", nullable=True
    )

    @field_validator("atol", mode="after")
    @classmethod
    def _atol(cls, v: dict[str, float]) -> dict[str, float]:
        allowed = {"p2", "y", "v", "xi", "i"}
        for key, val in v.items():
            if key not in allowed:
                raise ValueError(f"atol.{key} is not a state; allowed: {', '.join(sorted(allowed))}")
            if not (isinstance(val, (int, float)) and math.isfinite(val) and 1e-15 <= val <= 1e6):
                raise ValueError(f"atol.{key} = {val!r} is outside the allowed range 1e-15 .. 1e6")
        return {"p2": 1.0, "y": 1e-7, "v": 1e-6, "xi": 1e-6, "i": 1e-7, **v}


class Profile(_Physical):
    """An input profile: of the current (open loop), of the angle setpoint (closed loop), or of
    the chamber pressure p2 (the ``actuator_test`` kind, p2 imposed).

    ``ramp``: from ``start`` to ``end`` between ``t0`` and ``t0 + duration``, flat outside.
    ``sine``: ``offset + amplitude sin(2 pi frequency (t - t0))``.
    ``table``: piecewise linear through (``times``, ``values``), flat outside.
    Values are A (current), rad (setpoint) or Pa absolute (p2), or unit strings (``"30 kPa
    gauge"``). A p2 profile is continuous (a ramp needs a duration > 0): the chamber state
    follows it by its derivative.
    """

    of: ProfileOf = "setpoint"
    shape: ProfileShape = "ramp"
    start: float = 0.0
    end: float = 0.0
    t0: float = _q(0.0, "s", "s", 0.0, 3600.0, "Start time of the ramp or phase origin of the sine.")
    duration: float = _q(1.0, "s", "s", 0.0, 3600.0, "Ramp duration.")
    offset: float = 0.0
    amplitude: float = 0.0
    frequency: float = _q(1.0, "Hz", "Hz", 0.0, 1000.0, "Sine frequency.")
    times: list[float] = Field(default_factory=list, description="Table times (s), increasing.")
    values: list[float] = Field(default_factory=list, description="Table values (A or rad).")

    @model_validator(mode="before")
    @classmethod
    def _values_in_units(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        of = data.get("of", "setpoint")
        unit = _PROFILE_UNITS.get(of, _PROFILE_UNITS["setpoint"])[0]
        out = dict(data)
        for key in ("start", "end", "offset", "amplitude"):
            if key in out:
                out[key] = _parse_value(f"profile.{key}", out[key], unit)
        if "values" in out and isinstance(out["values"], list):
            out["values"] = [_parse_value("profile.values", v, unit) for v in out["values"]]
        if "times" in out and isinstance(out["times"], list):
            out["times"] = [_parse_value("profile.times", v, "s") for v in out["times"]]
        return out

    @model_validator(mode="after")
    def _check(self) -> Profile:
        if self.shape == "table":
            if len(self.times) < 1 or len(self.times) != len(self.values):
                raise ValueError("profile.times and profile.values need the same, non-zero length")
            if any(b <= a for a, b in zip(self.times, self.times[1:], strict=False)):
                raise ValueError("profile.times must increase")
        _unit, lim, disp, shown = _PROFILE_UNITS[self.of]
        if self.of == "p2" and self.shape == "ramp" and self.duration <= 0:
            raise ValueError("profile.duration = 0: a p2 profile must be continuous (a ramp over a time > 0)")
        vals = {"start": self.start, "end": self.end}
        if self.shape == "sine":
            vals = {
                "offset - amplitude": self.offset - abs(self.amplitude),
                "offset + amplitude": self.offset + abs(self.amplitude),
            }
        if self.shape == "table":
            vals = {f"values[{j}]": v for j, v in enumerate(self.values)}
        for name, v in vals.items():
            if not (math.isfinite(v) and lim[0] - 1e-12 <= v <= lim[1] + 1e-12):
                raise ValueError(
                    f"profile.{name} = {v * shown[0]:g} {shown[1]} is outside the allowed range {disp}"
                )
        return self


def _parse_value(name: str, v: Any, unit: str) -> float:
    try:
        out = to_si(v, unit)
    except UnitError as exc:
        raise ValueError(f"{name}: {exc}") from None
    if not math.isfinite(out):
        raise ValueError(f"{name} = {v!r} is not a finite number")
    return out


class Scenario(_Physical):
    """A simulation scenario (see the module docstring for the kinds).

    Examples
    --------
    >>> s = Scenario(kind="feedforward_step", target="80 deg", t_end=3.0)
    >>> round(s.target, 4)
    1.3963
    """

    kind: ScenarioKind = "feedforward_step"
    target: float = _q(
        80 * DEG,
        "rad",
        "deg",
        0.0,
        math.pi / 2,
        "Target plate opening of a step (feedforward_step, angle_step).",
    )
    current: float | None = _q(None, "A", "mA", 0.0, 0.1, "Current of a current_step.", nullable=True)
    initial_current: float = _q(
        0.0, "A", "mA", 0.0, 0.1, "Current before the step (used by start='equilibrium')."
    )
    t_step: float = _q(0.0, "s", "s", 0.0, 3600.0, "Time of the step.")
    t_end: float = _q(3.0, "s", "s", 1e-3, 3600.0, "Duration of the run.")
    start: StartKind = Field(
        "unpressurised",
        description="'unpressurised': the solenoid opens at t = 0, p2 = p0, piston on its "
        "closed stop (the paper's tests). 'equilibrium': the static balance at initial_current.",
    )
    profile: Profile | None = None
    controller: Controller = Field(default_factory=Controller)
    solver: Solver = Field(default_factory=Solver)
    changes: list[Change] = Field(
        default_factory=list,
        description="Parameters (or the current) that step or ramp during the run: "
        "[{param, at, until?, to}], see model.inputs. None by default.",
    )
    faults: list[Fault] = Field(
        default_factory=list,
        description="Faults during the run, each 'kind=size@T' (a step at T s), 'kind=size@T1~T2' (a "
        "ramp) or {kind, size, at, until?}; kinds: " + ", ".join(FAULT_KINDS) + " (see model.faults). "
        "The controller and its feed-forward do not know about them. None by default.",
    )

    @model_validator(mode="after")
    def _check_kind(self) -> Scenario:
        for name in required_fields(self.kind):
            if getattr(self, name) is None:
                meta = field_meta(Scenario, name)
                what = f"allowed range {_range_text(meta)}" if meta else "an object"
                raise ValueError(f"{self.kind} needs '{name}' ({what})")
        check_changes(self.changes)
        check_faults(self.faults)
        if self.profile is not None and "profile" in required_fields(self.kind):
            law_for(self.kind, self.profile.of)  # the kind takes a profile of this quantity
        return self

    @property
    def law(self) -> Law:
        """The scenario's command law and its flags (:data:`model.kinds.LAWS`)."""
        return law_for(self.kind, None if self.profile is None else self.profile.of)

    @property
    def closed_loop(self) -> bool:
        """True for the kinds with the angle feedback (angle_step, setpoint profiles)."""
        return self.law.closed_loop
