"""Results of a simulation: named series with units, and their step metrics."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .metrics import StepMetrics

# name: (SI unit, display unit, description) -- the one table of series units
SERIES: dict[str, tuple[str, str, str]] = {
    "t": ("s", "s", "time"),
    "p2": ("Pa", "kPa gauge", "control-chamber pressure (absolute in SI)"),
    "Q1": ("kg/s", "g/s", "mass flow in through the fixed orifice"),
    "Q2": ("kg/s", "g/s", "mass flow out through the nozzle-baffle curtain"),
    "gap": ("m", "mm", "nozzle-baffle gap x1"),
    "current": ("A", "mA", "torque-motor current (armature, after the lag if any)"),
    "y": ("m", "mm", "piston stroke from the closed stop"),
    "v": ("m/s", "mm/s", "piston velocity"),
    "theta": ("rad", "deg", "plate opening"),
    "F": ("N", "N", "aerodynamic load force on the piston"),
    "M": ("N*m", "N*m", "aerodynamic torque on the plate shaft"),
    "setpoint": ("rad", "deg", "angle setpoint (the target, open loop too)"),
}
METRIC_SERIES = ("p2", "y", "theta")


def series_table() -> dict[str, dict[str, Any]]:
    """Every series with its unit, display unit, description and the display conversion
    ``display = si * display_scale + display_offset``. A gauge display unit is relative to the
    run's ambient pressure: ``gauge_reference`` names that parameter (``p0``), and the offset
    served is the standard atmosphere's, the unit library's convention."""
    from .params import display_conversion

    out: dict[str, dict[str, Any]] = {}
    for k, (unit, display, text) in SERIES.items():
        scale, offset = display_conversion(unit, display)
        row: dict[str, Any] = {
            "unit": unit,
            "display_unit": display,
            "description": text,
            "display_scale": scale,
            "display_offset": offset,
        }
        if display.endswith(" gauge"):
            row["gauge_reference"] = "p0"
        out[k] = row
    return out


@dataclass(frozen=True)
class SimResult:
    """A simulation's output on the requested time grid.

    Attributes
    ----------
    t : ndarray
        Sample times (s).
    series : dict of str to ndarray
        Every series of :data:`SERIES` (SI), ``r["p2"]`` is a shortcut.
    metrics : dict of str to StepMetrics
        For p2, y and theta; ``r.metrics["p2"].settling_time_2pct`` is the paper's response time.
    events : list of dict
        End-stop contacts and releases: ``{"t", "event"}``.
    stats : dict
        Solver statistics (right-hand-side calls, segments).
    """

    t: np.ndarray
    series: dict[str, np.ndarray]
    metrics: dict[str, StepMetrics]
    params: Any = None
    scenario: Any = None
    events: list[dict[str, Any]] = field(default_factory=list)
    stats: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        if name == "t":
            return self.t
        return self.series[name]

    @property
    def units(self) -> dict[str, str]:
        """SI unit of every series."""
        return {k: SERIES[k][0] for k in ("t", *self.series)}

    @property
    def display_units(self) -> dict[str, str]:
        """Display unit of every series."""
        return {k: SERIES[k][1] for k in ("t", *self.series)}

    def to_dict(self, series: list[str] | None = None) -> dict[str, Any]:
        """A JSON-ready dict: params, scenario, units, series (lists) and metrics."""
        names = list(self.series) if series is None else [s for s in series if s != "t"]
        return {
            "params": None if self.params is None else self.params.model_dump(),
            "scenario": None if self.scenario is None else self.scenario.model_dump(),
            "units": {k: SERIES[k][0] for k in ("t", *names)},
            "display_units": {k: SERIES[k][1] for k in ("t", *names)},
            "series": {"t": self.t.tolist(), **{k: self.series[k].tolist() for k in names}},
            "metrics": {k: m.to_dict() for k, m in self.metrics.items()},
            "events": self.events,
        }
