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
    "top_travel_deg": 35.0,  # deg of travel over those ~2 kPa ("about 35 deg")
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


# ---- Section 4.2 and the abstract, every published number verbatim ----
D1_REF = 1.0e-3  # m, the d1 study's baseline (n held at 0.94)
V_REF = 50e-6  # m^3
T2_REF = 453.15  # K (180 degC)
# d1: the percentage change of the response time against the 1 mm baseline
D1_PCT: dict[float, float] = {1.25e-3: -27.22, 0.75e-3: 101.27, 0.5e-3: 355.7, 0.25e-3: 1719.94}
# V: "0.632 s becomes 0.316 s" at 25 mL; for 75 / 100 / 125 mL the time "is increased by" these
V_25_S = 0.316
V_QUOTE = "is increased by 0.632, 0.948 and 1.264 s"
V_INCREASE: dict[float, float] = {75e-6: 0.632, 100e-6: 0.948, 125e-6: 1.264}
# T2: the change of the response time against 180 degC (T0 follows)
T2_DELTA: dict[float, float] = {503.15: -0.032, 403.15: 0.048, 353.15: 0.1, 303.15: 0.168}
ABSTRACT_T2_S = 0.2  # the abstract: "a mere 0.2 s" from 30 to 230 degC
ABSTRACT_T2_QUOTE = "a mere 0.2 s"

# The one rule, fixed before any model value is read: compare the quantity the paper publishes
# (a percentage change for d1, a time for V, a delta for T2); "agrees" within +-5 % of it, with
# +-0.005 s absolute for a delta under 0.1 s.
RULE_REL = 0.05
RULE_ABS_DELTA_S = 0.005
RULE_TEXT = (
    "compare the quantity the paper publishes (a percentage change for d1, a time for V, a "
    f"delta for T2); the verdict is *agrees* within +-{RULE_REL * 100:g} % of that quantity "
    f"(+-{RULE_ABS_DELTA_S:g} s absolute for a delta under 0.1 s), *disagrees* otherwise. One "
    "rule for every row, no per-row tolerance, one parameter set for every case"
)
UNITS = {"pct": "%", "time": "s", "delta": "s"}


def rule_tolerance(published: float, kind: str) -> float:
    """The one rule's half-band around a published quantity (in its own unit).

    >>> rule_tolerance(-27.22, "pct"), rule_tolerance(0.048, "delta"), rule_tolerance(0.168, "delta")
    (1.361, 0.005, 0.0084)
    """
    tol = RULE_REL * abs(published)
    if kind == "delta" and abs(published) < 0.1:
        tol = RULE_ABS_DELTA_S
    return round(tol, 12)


@dataclass(frozen=True)
class Quoted:
    """A published number of Section 4.2 or the abstract beside the model's, under the one rule.

    ``published`` and ``model`` are the compared quantity (``kind``: ``pct`` a percentage change,
    ``time`` a time in s, ``delta`` a change of time in s); ``model`` is None when the case cannot
    run or its p2 does not settle, and ``note`` then is the verdict ("cannot run: <the model's
    error>" or "not settled ...").

    >>> q = Quoted("T2 = 230 degC", "-0.032 s", -0.032, -0.0318, "delta")
    >>> q.verdict(), q.cells()[3:5]
    ('agrees', ['+0.0002 s', '+- 0.005 s'])
    """

    case: str
    quote: str
    published: float
    model: float | None
    kind: str
    model_note: str = ""
    note: str = ""

    @property
    def difference(self) -> float | None:
        return None if self.model is None else self.model - self.published

    def agrees(self) -> bool | None:
        d = self.difference
        return None if d is None else abs(d) <= rule_tolerance(self.published, self.kind)

    def verdict(self) -> str:
        ok = self.agrees()
        if ok is None:
            return self.note or "cannot run: no result"
        return verdict(ok)

    def cells(self) -> list[str]:
        u = UNITS[self.kind]
        nd = 2 if self.kind == "pct" else 4 if self.kind == "delta" else 3
        if self.model is None:
            model = "-"
        else:
            model = fmt(self.model, nd, u) if self.kind == "time" else f"{self.model:+.{nd}f} {u}"
        d = self.difference
        du = "points" if self.kind == "pct" else u  # a difference of percentages: percentage points
        return [
            self.case,
            self.quote,
            model + (f" ({self.model_note})" if self.model_note else ""),
            "-" if d is None else f"{round(d, nd) + 0.0:+.{nd}f} {du}",
            f"+- {rule_tolerance(self.published, self.kind):.4g} {du}",
            self.verdict(),
        ]


def d1_implied() -> dict[str, Any]:
    """The times the paper's d1 percentages imply with its own 0.632 s baseline, and the
    least-squares fit ``t = a (1 mm / d1)^2`` through them (the law its n-held study should obey).

    >>> f = d1_implied()
    >>> round(f["a"], 3), round(f["excess_pct"], 1)
    (0.719, 13.8)
    """
    base = PAPER["response_time"]
    pts = sorted(D1_PCT.items(), reverse=True)
    x = [(D1_REF / d1) ** 2 for d1, _ in pts]
    t = [base * (1 + pct / 100) for _, pct in pts]
    a = sum(xi * ti for xi, ti in zip(x, t, strict=True)) / sum(xi * xi for xi in x)
    return {
        "points": [(d1, pct, xi, ti, ti / xi) for (d1, pct), xi, ti in zip(pts, x, t, strict=True)],
        "a": a,
        "excess_pct": (a / base - 1) * 100,
    }


def v_readings() -> list[dict[str, float]]:
    """The readings of "is increased by 0.632, 0.948 and 1.264 s" for 75 / 100 / 125 mL: an increase
    over the 0.632 s baseline, the time itself, an increase over the 25 mL time (0.316 s); and the
    time t ~ V gives from the baseline.

    >>> [round(r["over_25"], 3) for r in v_readings()] == [round(r["law"], 3) for r in v_readings()]
    True
    """
    base = PAPER["response_time"]
    return [
        {
            "V": v,
            "inc": inc,
            "over_base": base + inc,
            "becomes": inc,
            "over_25": V_25_S + inc,
            "law": base * v / V_REF,
        }
        for v, inc in V_INCREASE.items()
    ]


def t2_implied() -> list[tuple[float, float, float]]:
    """Per published T2: the time the delta implies, and the exponent m of ``t ~ T2^-m`` between
    it and 180 degC (the isothermal fixed chamber gives m = 0.5 exactly)."""
    base = PAPER["response_time"]
    return [
        (T, base + d, math.log((base + d) / base) / math.log(T2_REF / T)) for T, d in sorted(T2_DELTA.items())
    ]
