"""The checks: each row puts a figure the paper published (:data:`~validation.paper.PAPER`) beside
the model's value, the tolerance and the verdict."""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from model import Scenario, ServoParams, simulate
from model.actuator import holding_pressure
from model.aero import load_force
from model.sweeps import PAPER_STUDIES
from model.torque_motor import gap

from .facts import band_branches, kpa_g, monotone, ts
from .figures import Baseline, ClosedLoop, Sweeps
from .paper import (
    ABSTRACT_T2_QUOTE,
    ABSTRACT_T2_S,
    D1_PCT,
    D1_REF,
    DEG,
    PAPER,
    REFERENCE,
    RULE_REL,
    T2_DELTA,
    T2_REF,
    T_ALT_LONG,
    T_BASE,
    V_25_S,
    Check,
    Quoted,
    fmt,
    v_readings,
    verdict,
)
from .studies import Case, Study

LAW_TOL = 0.02  # the sweeps' scaling laws hold to 2 %


def breakaway_in_run(base: ServoParams, bl: Baseline) -> tuple[float, list[float]]:
    """p2 (kPa gauge) when the piston leaves its closed stop in the baseline run, and when."""
    r = bl.run
    leave = [e["t"] for e in r.events if e["event"] == "leaves closed stop"]
    p2 = float(kpa_g(np.interp(leave[0], r.t, r["p2"]), base)) if leave else math.nan
    return p2, leave


def response_time(bl: Baseline) -> Check:
    ts_ = bl.run.metrics["p2"].settling_time_2pct
    rel = None if ts_ is None else (ts_ - PAPER["response_time"]) / PAPER["response_time"]
    ok = rel is not None and abs(rel) <= PAPER["response_time_tol"]
    return Check(
        "response time (2 % settling of p2), feed-forward step to 80 deg",
        f"{PAPER['response_time']} s",
        fmt(ts_, 3, "s") + ("" if rel is None else f" ({rel * 100:+.1f} %)"),
        f"+- {PAPER['response_time_tol'] * 100:.0f} %",
        verdict(ok),
    )


def breakaway(base: ServoParams, bl: Baseline) -> Check:
    brk_static = float(kpa_g(base.breakaway_pressure_no_load, base))
    brk_model = float(kpa_g(base.breakaway_pressure, base))
    p2_break_dyn, _ = breakaway_in_run(base, bl)
    ok = abs(brk_static - PAPER["breakaway_kpa"]) <= PAPER["breakaway_tol_kpa"]
    return Check(
        "pressure to start the piston, preload / A1",
        f"~{PAPER['breakaway_kpa']:g} kPa gauge",
        f"{brk_static:.2f} kPa gauge (with F(0) and friction {brk_model:.2f}; in the baseline run the "
        f"piston leaves its stop at {p2_break_dyn:.2f})",
        f"+- {PAPER['breakaway_tol_kpa']:g} kPa",
        verdict(ok),
    )


def _branches_text(br: dict[str, tuple[float, float] | None]) -> tuple[str, float]:
    parts, total = [], 0.0
    for name in ("rising", "falling"):
        iv = br[name]
        if iv is None:
            parts.append(f"{name} branch: never in the band")
        else:
            parts.append(f"{name} branch {iv[0]:.1f} .. {iv[1]:.1f} deg ({iv[1] - iv[0]:.1f} deg)")
            total += iv[1] - iv[0]
    return "; ".join(parts), total


def top_of_travel(base: ServoParams, alt: ServoParams, lf: dict[str, float]) -> list[Check]:
    """The hot test: the openings whose holding pressure lies within 61..63 kPa gauge, per branch."""
    lo, hi = PAPER["top_lo_kpa"], PAPER["top_hi_kpa"]
    text, total = _branches_text(band_branches(base, lo, hi))
    alt_text, alt_total = _branches_text(band_branches(alt, lo, hi))
    travel = PAPER["top_travel_deg"]
    return [
        Check(
            "holding pressure near the top of travel (80 deg)",
            f"{lo:g}-{hi:g} kPa gauge",
            f"{lf['ph80']:.2f} kPa gauge (peak {lf['ph_peak']:.2f} at {lf['ph_peak_deg']:.1f} deg, "
            f"{lf['ph90']:.2f} at 90 deg)",
            "inside the band",
            verdict(lo <= lf["ph80"] <= hi),
        ),
        Check(
            f"hot test: openings whose holding pressure lies within {lo:g}..{hi:g} kPa gauge (no friction)",
            f"about {travel:g} deg while p2 went from {hi:g} to {lo:g} kPa gauge",
            f"{text}; together {total:.1f} deg. b0 = {alt.b0 / DEG:.0f} deg: {alt_text}; together "
            f"{alt_total:.1f} deg",
            f"+- {RULE_REL * 100:g} % (the one rule)",
            verdict(abs(total - travel) <= RULE_REL * travel),
        ),
    ]


def load(base: ServoParams, lf: dict[str, float], la: dict[str, float]) -> list[Check]:
    F80 = float(load_force(80 * DEG, base))
    rows = [
        Check(
            "load force F(80 deg), Eq. 12",
            f"{PAPER['F80']} N",
            f"{F80:.2f} N",
            f"+- {PAPER['F80_tol']} N",
            verdict(abs(F80 - PAPER["F80"]) <= PAPER["F80_tol"]),
        ),
        Check(
            "peak of F",
            f"near {PAPER['F_peak_deg']:g} deg",
            f"{lf['F_peak_deg']:.1f} deg",
            f"+- {PAPER['peak_tol_deg']:g} deg",
            verdict(abs(lf["F_peak_deg"] - PAPER["F_peak_deg"]) <= PAPER["peak_tol_deg"]),
        ),
    ]
    for lab, fx in (
        (f"paper preset, b0 = {lf['b0']:.0f} deg, g0 = {lf['g0']:.2f} deg", lf),
        (f"b0 = {la['b0']:.0f} deg, g0 = {la['g0']:.1f} deg", la),
    ):
        rows.append(
            Check(
                f"peak of the measured torque M = F dy/dtheta ({lab})",
                f"near {PAPER['M_peak_deg']:g} deg",
                f"{fx['M_peak_deg']:.1f} deg (largest rod angle {fx['rod_max_deg']:.1f} deg)",
                f"+- {PAPER['peak_tol_deg']:g} deg",
                verdict(abs(fx["M_peak_deg"] - PAPER["M_peak_deg"]) <= PAPER["peak_tol_deg"]),
            )
        )
    return rows


def n_family(base: ServoParams, nff: list[dict[str, float]]) -> list[Check]:
    """Eq. 13's n, and the three trends of the n-family (ordered by N_FAMILY: n falling)."""
    spreads = [f["range"] for f in nff]
    nl = [f["nonlin_pct"] for f in nff]
    ok_nl = bool(nl[-1] == max(nl)) and monotone(nl, decreasing=False) is True
    ctrl = [f["controllable_deg"] for f in nff]
    ok_ctrl = all(a <= b + 1e-9 for a, b in itertools.pairwise(ctrl)) and ctrl[0] < ctrl[-1]
    return [
        Check(
            "throttling ratio n, Eq. 13",
            f"{PAPER['n']}",
            f"{base.n:.4f}",
            f"+- {PAPER['n_tol']}",
            verdict(abs(base.n - PAPER["n"]) <= PAPER["n_tol"]),
        ),
        Check(
            "n-family: a smaller n spreads p2 between its limits",
            "range widens as n falls",
            "range over the gap 0..lc0: " + ", ".join(f"n = {f['n']:g}: {f['range']:.1f} kPa" for f in nff),
            "monotonic",
            verdict(monotone(spreads, decreasing=False)),
        ),
        Check(
            "n-family: a smaller n makes the curve less linear",
            "non-linearity grows as n falls",
            "largest deviation from a straight line, % of range: "
            + ", ".join(f"n = {f['n']:g}: {f['nonlin_pct']:.1f}" for f in nff),
            "monotonic",
            "**partly**: only the smallest n is the least linear"
            if nl[-1] == max(nl) and not ok_nl
            else verdict(ok_nl),
        ),
        Check(
            "n-family: a larger n narrows the controllable range",
            "range narrows as n grows",
            "openings reachable on the stable branch while supplied (0 mA .. peak): "
            + ", ".join(f"n = {f['n']:g}: {f['controllable_deg']:.1f} deg" for f in nff),
            "non-increasing with n",
            verdict(ok_ctrl),
        ),
    ]


# ---- the sweeps: direction and the physical scaling law of the isothermal fixed-volume chamber
def ts_list(st: Study) -> list[float | None]:
    return [ts(c.result) for c in st.cases]


def law_ratios(st: Study, law: Callable[[float, float], float]) -> list[float | None]:
    """``t / t(reference) / law(value, reference)`` per case (1 = the law holds exactly)."""
    spec = PAPER_STUDIES[st.name]
    t_all = ts_list(st)
    ref = t_all[spec["values"].index(spec["reference"])]
    return [
        None if t is None or ref is None else t / ref / law(v, spec["reference"])
        for t, v in zip(t_all, spec["values"], strict=True)
    ]


def _spread(xs: Sequence[float | None]) -> float:
    return max(x for x in xs if x) / min(x for x in xs if x)


def spreads(sw: Sweeps) -> tuple[float, float, float]:
    """Slowest over fastest response time of the T2, V and d1 studies."""
    return _spread(ts_list(sw.T2)), _spread(ts_list(sw.V)), _spread(ts_list(sw.d1))


def _d1_law(v: float, ref: float) -> float:
    return (ref / v) ** 2


def _V_law(v: float, ref: float) -> float:
    return v / ref


def _T2_law(v: float, ref: float) -> float:
    return math.sqrt(ref / v)


def _d1_sweep(d1: Study) -> Check:
    d1_ts = ts_list(d1)
    d1_ok = monotone([t for t in d1_ts if t is not None], decreasing=True)
    d1_law = law_ratios(d1, _d1_law)
    d1_fail = [c for c in d1.cases if c.result is None]
    return Check(
        "d1 sweep (n held): a larger d1 is faster",
        "faster as d1 grows",
        ", ".join(
            f"{c.value * 1e3:g} mm: " + (fmt(ts(c.result), 3, "s") if c.result else "cannot run")
            for c in d1.cases
        )
        + "; t / t(1 mm) / (1 mm / d1)^2 = "
        + ", ".join(fmt(x, 3) for x in d1_law if x is not None),
        "monotonic; law ratio 1 +- 0.02",
        verdict(bool(d1_ok) and all(abs(x - 1) <= LAW_TOL for x in d1_law if x is not None))
        + ("; 0.25 mm cannot run (see below)" if d1_fail else ""),
    )


def _V_sweep(V: Study) -> Check:
    V_law = law_ratios(V, _V_law)
    return Check(
        "V sweep: a smaller V is faster",
        "faster as V falls",
        ", ".join(f"{c.value * 1e6:g} mL: {fmt(ts(c.result), 3, 's')}" for c in V.cases)
        + "; t / t(50 mL) / (V / 50 mL) = "
        + ", ".join(fmt(x, 3) for x in V_law),
        "monotonic; law ratio 1 +- 0.02",
        verdict(
            bool(monotone(ts_list(V), decreasing=False))
            and all(x is not None and abs(x - 1) <= LAW_TOL for x in V_law)
        ),
    )


def _T2_sweep(sw: Sweeps) -> Check:
    T_law = law_ratios(sw.T2, _T2_law)
    T_spread, V_spread, d1_spread = spreads(sw)
    return Check(
        "T2 sweep (T0 follows): the temperature matters little",
        "small effect",
        ", ".join(f"{c.value - 273.15:g} degC: {fmt(ts(c.result), 3, 's')}" for c in sw.T2.cases)
        + f"; slowest / fastest = {T_spread:.2f} (V sweep {V_spread:.2f}, d1 sweep {d1_spread:.2f}); "
        + "t / t(180 degC) / sqrt(453 K / T2) = "
        + ", ".join(fmt(x, 3) for x in T_law),
        "smallest spread of the three; law ratio 1 +- 0.02",
        verdict(
            T_spread < V_spread
            and T_spread < d1_spread
            and all(x is not None and abs(x - 1) <= LAW_TOL for x in T_law)
        ),
    )


def sweeps(sw: Sweeps) -> list[Check]:
    return [_d1_sweep(sw.d1), _V_sweep(sw.V), _T2_sweep(sw)]


def end_of_step(alt: ServoParams, bl: Baseline) -> Check:
    th_final = float(bl.run["theta"][-1]) / DEG
    th_final_alt = float(bl.alt_run["theta"][-1]) / DEG
    th_alt_long = float(bl.alt_long["theta"][-1]) / DEG
    i_ff = float(bl.run["current"][-1]) * 1e3
    return Check(
        "opening at the end of the open-loop step",
        f"{PAPER['target_deg']:g} deg (the step's target)",
        f"{th_final:.1f} deg at {T_BASE:g} s ({i_ff:.2f} mA); "
        f"b0 = {alt.b0 / DEG:.0f} deg: {th_final_alt:.1f} deg, creeping to {th_alt_long:.1f} deg at "
        f"{T_ALT_LONG:g} s",
        "+- 2 deg",
        verdict(abs(th_final - PAPER["target_deg"]) <= 2.0),
    )


NOT_CHECKED = Check(
    "static flapper curve against the test (paper: 1.78 % RMS); actuator curve (paper: within 3 kPa)",
    "test points",
    "the test points are not published with the figures the model is checked against",
    "-",
    "not checked",
)


def paper_checks(
    base: ServoParams,
    alt: ServoParams,
    lf: dict[str, float],
    la: dict[str, float],
    nff: list[dict[str, float]],
    bl: Baseline,
    sw: Sweeps,
) -> list[Check]:
    """Every row of the paper-against-model table, in the report's order."""
    return [
        response_time(bl),
        breakaway(base, bl),
        *top_of_travel(base, alt, lf),
        *load(base, lf, la),
        *n_family(base, nff),
        *sweeps(sw),
        end_of_step(alt, bl),
        *held_load_rows(bl),
        *chamber_rows(bl),
        *actuator_test_rows(base),
        NOT_CHECKED,
    ]


def reference_rows(bl: Baseline, tau_eq8: float | None, cl: ClosedLoop) -> list[list[str]]:
    """The reference calculation's figures (not published by the paper) beside the model's."""
    m = bl.run.metrics["p2"]
    i_ff = float(bl.run["current"][-1]) * 1e3
    return [
        ["t63 of p2 (63.2 % of the change)", f"~{REFERENCE['t63']} s", fmt(m.t63, 3, "s")],
        ["Eq. 8 time constant at 80 deg", f"~{REFERENCE['tau_eq8']} s", fmt(tau_eq8, 3, "s")],
        [
            "closed loop: 2 % settling time of theta, angle_step to 80 deg",
            f"~{REFERENCE['closed_loop_ts']} s",
            fmt(cl.runs[0][1].metrics["theta"].settling_time_2pct, 3, "s"),
        ],
        ["feed-forward current holding 80 deg", "~18 mA", f"{i_ff:.2f} mA"],
    ]


# ---- Section 4.2 and the abstract: every published number beside the model's, one rule ----
def _case(st: Study, value: float) -> Case:
    return next(c for c in st.cases if math.isclose(c.value, value, rel_tol=1e-9))


def _why(c: Case) -> str:
    """The verdict of a row without a model value: the model's error, or that p2 did not settle."""
    if c.result is None:
        return "cannot run: " + (c.error or "no result")
    return f"not settled within the {float(c.result.t[-1]):g} s run"


def _vent_flag(c: Case) -> str:
    """Flags a case whose gap exceeds d2/4, where the printed curtain formula pi d2 x1 describes a
    vent larger than the nozzle's bore."""
    q = c.params
    i_end = float(c.result["current"][-1]) if c.result is not None else 0.0
    x1 = float(gap(i_end, q))
    at = f"at {i_end * 1e3:.2f} mA" if c.result is not None else "at 0 mA"
    return f"gap {at} {x1 * 1e3:.4f} mm > d2/4 = {q.d2 / 4 * 1e3:.4f} mm" if x1 > q.d2 / 4 else ""


def d1_rows(d1: Study) -> list[Quoted]:
    """The percentage change of the response time against the 1 mm case (n held)."""
    t_ref = ts(_case(d1, D1_REF).result)
    rows = []
    for v, pct in sorted(D1_PCT.items(), reverse=True):
        c = _case(d1, v)
        t = ts(c.result)
        model = None if t is None or t_ref is None else (t / t_ref - 1) * 100
        notes = [n for n in (fmt(t, 3, "s") if t is not None else "", _vent_flag(c)) if n]
        rows.append(
            Quoted(
                f"d1 = {v * 1e3:g} mm (n held at 0.94), change against 1 mm",
                f"{pct:+g} % (implies {PAPER['response_time'] * (1 + pct / 100):.3f} s)",
                pct,
                model,
                "pct",
                "; ".join(notes),
                "" if model is not None else _why(c),
            )
        )
    return rows


def V_rows(V: Study) -> list[Quoted]:
    """The 25 mL time, and the "increased by" times under the reading the model is compared with
    (an increase over the 25 mL time: the only reading that keeps t ~ V, see the page)."""
    t25 = ts(_case(V, 25e-6).result)
    rows = [
        Quoted("V = 25 mL", f'"0.632 s becomes {V_25_S} s"', V_25_S, t25, "time", note=_why(_case(V, 25e-6)))
    ]
    for r in v_readings():
        c = _case(V, r["V"])
        rows.append(
            Quoted(
                f"V = {r['V'] * 1e6:g} mL",
                f'"increased by {r["inc"]:g} s": {r["over_25"]:.3f} s (over the 25 mL time)',
                r["over_25"],
                ts(c.result),
                "time",
                note=_why(c),
            )
        )
    return rows


def T2_rows(T2: Study) -> list[Quoted]:
    """The change of the response time against 180 degC, and the abstract's 30 -> 230 degC span."""
    t_ref = ts(_case(T2, T2_REF).result)

    def delta(a: float | None, b: float | None) -> float | None:
        return None if a is None or b is None else a - b

    rows = []
    for T, d in sorted(T2_DELTA.items(), reverse=True):
        t = ts(_case(T2, T).result)
        rows.append(
            Quoted(
                f"T2 = {T - 273.15:g} degC, change against 180 degC",
                f"{d:+g} s",
                d,
                delta(t, t_ref),
                "delta",
                fmt(t, 3, "s") if t is not None else "",
                _why(_case(T2, T)),
            )
        )
    t30, t230 = ts(_case(T2, 303.15).result), ts(_case(T2, 503.15).result)
    rows.append(
        Quoted(
            "abstract: 30 -> 230 degC",
            f'"{ABSTRACT_T2_QUOTE}"',
            ABSTRACT_T2_S,
            delta(t30, t230),
            "delta",
            f"{fmt(t30, 3, 's')} - {fmt(t230, 3, 's')}",
            "a case did not run or did not settle",
        )
    )
    return rows


def published_rows(bl: Baseline, sw: Sweeps) -> list[Quoted]:
    """Every published number of Section 4.2 and the abstract, in the paper's order."""
    base_row = Quoted(
        "baseline: d1 = 1 mm, V = 50 mL, T2 = 180 degC",
        f"{PAPER['response_time']} s",
        PAPER["response_time"],
        ts(bl.run),
        "time",
        note="not settled within the run",
    )
    return [base_row, *d1_rows(sw.d1), *V_rows(sw.V), *T2_rows(sw.T2)]


def held_load_rows(bl: Baseline) -> list[Check]:
    """The paper's dynamic study with the load held at F(80 deg) (``load_model = held_at_target``),
    when the model has that option."""
    if bl.held is None:
        return [
            Check(
                "open-loop step with the load held at F(80 deg) = 35.2 N",
                "0.632 s; 80 deg",
                "needs the model option load_model = held_at_target (not in this model version)",
                "-",
                "not run",
            )
        ]
    r = bl.held
    th = float(r["theta"][-1]) / DEG
    t_held = ts(r)
    ok = t_held is not None and abs(t_held - PAPER["response_time"]) <= RULE_REL * PAPER["response_time"]
    return [
        Check(
            "open-loop step, load held at F(80 deg) (load_model = held_at_target): response time",
            f"{PAPER['response_time']} s",
            fmt(t_held, 3, "s") + f" (angle-dependent load: {fmt(ts(bl.run), 3, 's')})",
            f"+- {RULE_REL * 100:g} %",
            verdict(ok),
        ),
        Check(
            "open-loop step, load held at F(80 deg): opening at the end",
            f"{PAPER['target_deg']:g} deg",
            f"{th:.1f} deg at {r.t[-1]:g} s "
            f"(angle-dependent load: {float(bl.run['theta'][-1]) / DEG:.1f} deg)",
            "+- 2 deg",
            verdict(abs(th - PAPER["target_deg"]) <= 2.0),
        ),
    ]


def chamber_rows(bl: Baseline) -> list[Check]:
    """Section 2 calls the chamber's process adiabatic, while Eq. 6 (and so Eq. 7) is isothermal:
    the paper's 0.632 s under each reading, the fixed volume either way."""
    if bl.adiabatic is None:
        return []
    t_iso, t_adi = ts(bl.run), ts(bl.adiabatic)
    pub = PAPER["response_time"]

    def close(t: float | None) -> bool:
        return t is not None and abs(t - pub) <= RULE_REL * pub

    ratio = (
        "" if t_iso is None or t_adi is None else f"; isothermal / adiabatic = {t_iso / t_adi:.3f} (k = 1.4)"
    )
    return [
        Check(
            "chamber as Eq. 6 writes it: isothermal, fixed V (chamber = isothermal, the paper preset)",
            f"{pub} s",
            fmt(t_iso, 3, "s"),
            f"+- {RULE_REL * 100:g} %",
            verdict(close(t_iso)),
        ),
        Check(
            "chamber as Section 2 words it: adiabatic, fixed V (chamber = adiabatic)",
            f"{pub} s",
            fmt(t_adi, 3, "s") + ratio,
            f"+- {RULE_REL * 100:g} %",
            verdict(close(t_adi)),
        ),
    ]


ACTUATOR_RAMP_S = 30.0  # s up from ambient to 90 kPa gauge, as long back down: slow against the plate


def actuator_test_rows(base: ServoParams) -> list[Check]:
    """The paper's actuator test as it runs it (its Fig. 10): p2 imposed (``actuator_test``), a
    slow ramp up from ambient past the holding pressure's peak and back down; where the plate
    moves, and how far the quasi-static run lies from the static curve, against "within 3 kPa"."""
    prof = {
        "of": "p2",
        "shape": "table",
        "times": [0.0, ACTUATOR_RAMP_S, 2 * ACTUATOR_RAMP_S],
        "values": ["0 kPa gauge", "90 kPa gauge", "0 kPa gauge"],
    }
    r = simulate(base, Scenario(kind="actuator_test", profile=prof, t_end=2 * ACTUATOR_RAMP_S), n_points=6001)
    ev = {e["event"]: e["t"] for e in reversed(r.events)}  # the first of each kind
    p2g = (r["p2"] - base.p0) / 1e3
    th = r["theta"]
    leave, snap = (float(np.interp(ev[k], r.t, p2g)) for k in ("leaves closed stop", "open stop"))
    back = float(np.interp(ev["leaves open stop"], r.t, p2g))
    grid = np.linspace(0.0, base.theta_max, 9001)
    th_peak = float(grid[int(np.argmax(holding_pressure(grid, base)))])
    # the rising branch, below the peak where the plate starts to run away
    moving = (r.t < ev["open stop"]) & (th > math.radians(1.0)) & (th < th_peak - math.radians(2.0))
    off = float(np.max(np.abs(r["p2"][moving] - holding_pressure(th[moving], base)))) / 1e3
    band = (r.t < ev["open stop"]) & (p2g >= 61.0) & (p2g <= 63.0)
    swing = math.degrees(float(np.ptp(th[band]))) if np.any(band) else 0.0
    return [
        *_hysteresis_rows(prof),
        Check(
            "actuator test (p2 ramped up, Fig. 10): the plate leaves its closed stop",
            f"about {PAPER['breakaway_kpa']:g} kPa gauge",
            f"{leave:.1f} kPa gauge; it snaps to the open stop at {snap:.1f} kPa gauge, past the "
            f"peak, and leaves it on the way down at {back:.1f} kPa gauge",
            f"+- {RULE_REL * 100:g} %",
            verdict(abs(leave - PAPER["breakaway_kpa"]) <= RULE_REL * PAPER["breakaway_kpa"]),
        ),
        Check(
            "actuator test: p2 against the opening, the ramp up against the static curve",
            "within 3 kPa (the paper's model against its test)",
            f"largest difference of p2 from the holding pressure on the rising branch {off:.2f} kPa "
            f"(the friction band Fc/A1 = "
            f"{base.Fc / base.A1 / 1e3:.2f} kPa); between 61 and 63 kPa gauge the plate moves "
            f"{swing:.1f} deg",
            "<= 3 kPa",
            verdict(off <= 3.0),
        ),
    ]


def _hysteresis_rows(prof: dict[str, Any]) -> list[Check]:
    """The same ramp under the ``physical`` preset's sticking friction: the opening curves up and
    down differ; the widest gap in p2 at one opening, against 2 Fs/A1."""
    phys = ServoParams.preset("physical")
    if phys.friction != "stick_slip":
        return []
    r = simulate(phys, Scenario(kind="actuator_test", profile=prof, t_end=2 * ACTUATOR_RAMP_S), n_points=6001)
    th, p2 = r["theta"], r["p2"]
    off = p2 - holding_pressure(th, phys)  # the net force over A1: p2 is imposed
    ev = {e["event"]: e["t"] for e in reversed(r.events)}  # the first of each kind
    mid = (th > math.radians(5.0)) & (th < math.radians(60.0))  # below the peak, off the stops
    up = mid & (r.t < ev["open stop"])
    down = mid & (r.t > ev["leaves open stop"] + 1.5)  # after the drop from the open stop rebounds
    width = (float(off[up].max()) - float(off[down].min())) / 1e3 if up.any() and down.any() else math.nan
    expect = 2 * phys.Fs / phys.A1 / 1e3
    return [
        Check(
            "physical preset (stick_slip): the actuator test's hysteresis, up against down",
            "none published (the paper's friction is not given)",
            f"p2 leads the holding curve opening and lags it closing: the two lie up to {width:.2f} kPa "
            f"apart; 2 Fs/A1 = {expect:.2f} kPa",
            "2 Fs/A1 +- 5 %",
            verdict(abs(width - expect) <= RULE_REL * expect),
        )
    ]
