"""What the paper published, the report's fixed choices, and the row a check makes.

The published figures are those of the model specification (F. Yang et al., Aerospace 11(11) 868,
2024, "What the paper measured"); each check in :mod:`validation.checks` puts one of them beside
the model's value, its tolerance and the verdict.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

DEG = math.pi / 180.0

# The published figures (model specification, "What the paper measured") and their tolerances.
PAPER: dict[str, Any] = {
    "response_time": 0.632,  # s, 2 % settling time of p2, feedforward_step to 80 deg
    "response_time_tol": 0.05,  # relative (the "within 5 %")
    "breakaway_kpa": 26.0,  # kPa gauge, preload over area
    "breakaway_tol_kpa": 1.0,
    "top_lo_kpa": 61.0,  # kPa gauge, hot test near the top of travel
    "top_hi_kpa": 63.0,
    "top_travel_deg": 35.0,  # deg of travel over those ~2 kPa
    "top_travel_tol_deg": 10.0,  # read off a test trace: coarse
    "F80": 35.2,  # N
    "F80_tol": 0.1,
    "F_peak_deg": 61.0,
    "M_peak_deg": 65.0,
    "peak_tol_deg": 3.0,
    "n": 0.94,
    "n_tol": 0.005,
    "target_deg": 80.0,
}
# The reference calculation's figures quoted by the specification (not published by the paper).
REFERENCE = {"t63": 0.18, "tau_eq8": 0.15, "closed_loop_ts": 0.5}

ALT_LINKAGE = {"b0": -26.0 * DEG, "g0": 30.2 * DEG}  # puts the M peak at 65 deg, rod near toggle

T_BASE = 3.0  # s, the baseline run (as the CLI's check)
T_SWEEP = 6.0  # s, long enough for the slowest case (d1 = 0.5 mm) to settle before the end
T_ALT_LONG = 30.0  # s, the alternative linkage creeps towards its static balance
T_PHYS = 20.0  # s, the growing chamber settles an order of magnitude slower


@dataclass(frozen=True)
class Check:
    """One row of the paper-against-model table: what is checked, the published value, the
    model's value, the tolerance and the verdict (all as the report prints them).

    >>> Check("n", "0.94", "0.9400", "+- 0.005", verdict(True)).cells()
    ['n', '0.94', '0.9400', '+- 0.005', 'agrees']
    """

    name: str
    published: str
    model: str
    tolerance: str
    verdict: str

    def cells(self) -> list[str]:
        return [self.name, self.published, self.model, self.tolerance, self.verdict]


def verdict(ok: bool | None) -> str:
    """``agrees``, ``**disagrees**`` or ``n/a`` (nothing to judge).

    >>> verdict(False), verdict(None)
    ('**disagrees**', 'n/a')
    """
    return "n/a" if ok is None else ("agrees" if ok else "**disagrees**")


def fmt(x: float | None, nd: int = 3, unit: str = "") -> str:
    """A number for the report; ``None`` or a non-finite value (undefined, e.g. not settled) prints
    as 'n/a'.

    >>> fmt(0.6321, 3, "s"), fmt(None)
    ('0.632 s', 'n/a')
    """
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    s = f"{x:.{nd}f}"
    return f"{s} {unit}".rstrip()
