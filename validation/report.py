"""``reproduce(output_dir)``: run every figure, check it against the paper, render the page."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from model import ServoParams, SimResult
from model.actuator import holding_pressure, static_opening
from model.aero import load_force
from model.flow import critical_ratio, static_pressure
from model.linearize import linearize
from model.linkage import dy_dtheta, y_of_theta
from model.torque_motor import gap

from . import checks
from .facts import band_branches, kpa_g, linkage_facts, n_family_facts, ratio, ts
from .figures import (
    Baseline,
    ClosedLoop,
    Physical,
    Sweeps,
    baseline,
    closed_loop,
    fig07_load,
    fig08_torque_motor,
    fig09_flapper,
    fig10_actuator,
    fig13_24_sweeps,
    n_family,
    physical_vs_paper,
)
from .paper import (
    ALT_LINKAGE,
    D1_REF,
    DEG,
    PAPER,
    RULE_TEXT,
    T_ALT_LONG,
    T_BASE,
    T_SWEEP,
    V_QUOTE,
    d1_implied,
    fmt,
    t2_implied,
    v_readings,
)
from .plots import pyplot
from .render import checks_table, md_table, quoted_table, render
from .studies import T_EXTEND_MAX, Study


# ---------------- the values the prose quotes ----------------
def _static_values(base: ServoParams) -> dict[str, Any]:
    rc = critical_ratio(base.k)
    return {
        "rc": rc,
        "choke_kpa": (base.p0 / rc - base.p0) / 1e3,
        "gap_0mA_mm": float(gap(0.0, base)) * 1e3,
        "gap_imax_mm": float(gap(base.i_max, base)) * 1e3,
        "i_max_mA": base.i_max * 1e3,
        "p2_0mA": float(kpa_g(static_pressure(gap(0.0, base), base), base)),
        "p2_imax": float(kpa_g(static_pressure(gap(base.i_max, base), base), base)),
        "p1_kpa": kpa_g(base.p1, base),
        "friction_band_kpa": base.Fc / base.A1 / 1e3,
        "smooth_damper": base.Fc / base.v_smooth,
        "V_mL": base.V * 1e6,
    }


def _ripple(base: ServoParams, r: SimResult) -> dict[str, float]:
    """The ripple on the piston speed: the piston's own mode on the spring and the load gradient."""
    from scipy.signal import find_peaks

    early = r.t < 0.7
    pk, _ = find_peaks(r["v"][early])
    ripple_hz = 1.0 / float(np.diff(r.t[early][pk]).mean()) if pk.size > 2 else math.nan
    fn = []
    for th_n in np.linspace(10 * DEG, 50 * DEG, 9):
        hh = 1e-4
        dF = float(load_force(th_n + hh, base) - load_force(th_n - hh, base)) / (2 * hh)
        k_eff = base.ky + dF / float(dy_dtheta(th_n, base))
        fn.append(math.sqrt(max(k_eff, 0.0) / base.my) / (2 * math.pi))
    return {"ripple_hz": ripple_hz, "fn_lo": min(fn), "fn_hi": max(fn)}


def _baseline_values(
    base: ServoParams, alt: ServoParams, bl: Baseline, lf: dict[str, float]
) -> dict[str, Any]:
    m = bl.run.metrics["p2"]
    p2_break_dyn, leave = checks.breakaway_in_run(base, bl)
    p2_alt_end = float(bl.alt_run["p2"][-1])
    return {
        "th_final": float(bl.run["theta"][-1]) / DEG,
        "th_final_alt": float(bl.alt_run["theta"][-1]) / DEG,
        "th_alt_long": float(bl.alt_long["theta"][-1]) / DEG,
        "i_ff": float(bl.run["current"][-1]) * 1e3,
        "p2_final": float(kpa_g(bl.run["p2"][-1], base)),
        "settling": fmt(m.settling_time_2pct, 3, "s"),
        "t63": fmt(m.t63, 3, "s"),
        "rise_time": fmt(m.rise_time, 3, "s"),
        "leave_t": leave[0] if leave else math.nan,
        "p2_break_dyn": p2_break_dyn,
        "alt_ts": fmt(ts(bl.alt_run), 3, "s"),
        "alt_sf": float(static_opening(p2_alt_end, alt)) / DEG,
        "alt_sf_lo": float(static_opening(p2_alt_end - alt.Fc / alt.A1, alt)) / DEG,
        "swept": float(base.A1 * bl.run["y"][-1]) * 1e6,
        "swept80": lf["swept_mL_80"],
        **_ripple(base, bl.run),
    }


def _d1_025_values(d1: Study, ph_peak: float) -> dict[str, str]:
    """d1 = 0.25 mm with n held: why it cannot run (the capped curtain), or that it runs."""
    c = d1.cases[0]
    q = c.params
    gap0, cap = float(gap(0.0, q)) * 1e3, q.d2 / 4 * 1e3
    if c.result is not None:
        i_end = float(c.result["current"][-1])
        x1 = float(gap(i_end, q)) * 1e3
        text = (
            f"* **d1 = 0.25 mm with n held runs** (d2 = {q.d2 * 1e3:.3f} mm): p2 settles in "
            f"{fmt(ts(c.result), 3, 's')}. Its gap ({x1:.4f} mm at {i_end * 1e3:.2f} mA) "
            + ("exceeds" if x1 > cap else "stays below")
            + f" d2/4 = {cap:.4f} mm, where the printed curtain area pi d2 x1 equals the bore "
            "pi d2^2/4; beyond it the formula describes a vent larger than the nozzle itself."
        )
        return {"d1_025_text": text}
    sub = c.substitute
    p_lo = float(kpa_g(static_pressure(gap(0.0, q), q), q))
    p_hi = float(kpa_g(static_pressure(gap(q.i_max, q), q), q))
    text = (
        f"* **d1 = 0.25 mm with n held cannot run** (the model: {c.error}). Holding n = {q.n:.2f} puts "
        f"d2 at {q.d2 * 1e3:.3f} mm. The curtain area pi d2 x1 is capped at the nozzle bore pi d2^2/4, "
        f"reached at x1 = d2/4 = {cap:.4f} mm, below the gap at 0 mA ({gap0:.4f} mm). The vent is "
        f"then at most {math.pi / 4 * q.d2**2 * 1e6:.4f} mm^2 against an orifice of "
        f"{math.pi / 4 * q.d1**2 * 1e6:.4f} mm^2, so the valve only gives {p_lo:.1f} .. {p_hi:.1f} "
        f"kPa gauge over 0..{q.i_max * 1e3:g} mA, all above the peak holding pressure "
        f"({ph_peak:.2f} kPa gauge): whatever the current, the plate runs to the open stop. The "
        "figure shows the 0 mA run (dashed"
        + (f"; it ends at {float(sub['theta'][-1]) / DEG:.1f} deg" if sub is not None else "")
        + "). The paper's n-held curves for 0.25 mm assume the uncapped curtain formula, which for "
        "d2 < 4 x1 describes a vent larger than the nozzle itself; its row above fills in once the "
        "model runs the printed formula."
    )
    return {"d1_025_text": text}


def _hot_values(base: ServoParams) -> dict[str, Any]:
    """The hot test: the openings within 61..63 kPa gauge, per branch of the holding pressure."""
    br = band_branches(base, PAPER["top_lo_kpa"], PAPER["top_hi_kpa"])
    parts = [
        f"{iv[0]:.1f} .. {iv[1]:.1f} deg on the {name} branch ({iv[1] - iv[0]:.1f} deg)"
        for name, iv in br.items()
        if iv is not None
    ]
    th = np.linspace(0.0, base.theta_max, 90001)
    above = th[kpa_g(holding_pressure(th, base), base) >= PAPER["top_lo_kpa"]]
    return {
        "hot_text": " and ".join(parts) or "no opening",
        "hot_total": sum(iv[1] - iv[0] for iv in br.values() if iv is not None),
        "hot_top": float(above.max()) / DEG if above.size else math.nan,
    }


def _n_family_values(nff: list[dict[str, float]]) -> dict[str, Any]:
    nl = [f["nonlin_pct"] for f in nff]
    rows = [
        [
            f"{f['n']:g}",
            f"{f['d2_mm']:.2f}",
            f"{f['p2_min']:.1f} .. {f['p2_max']:.1f}",
            f"{f['range']:.1f}",
            f"{f['nonlin_pct']:.1f}",
            f"{f['p2_0mA']:.1f}",
            f"{f['theta_0mA']:.1f}",
            f"{f['controllable_deg']:.1f}",
        ]
        for f in nff
    ]
    header = [
        "n",
        "d2 (mm)",
        "p2 over gap 0..lc0 (kPa gauge)",
        "range (kPa)",
        "non-linearity (%)",
        "p2 at 0 mA (kPa gauge)",
        "opening at 0 mA (deg)",
        "controllable openings (deg)",
    ]
    return {
        "nl_small_n": nl[-1],
        "nl_large_n": nl[0],
        "nl_least_n": nff[int(np.argmin(nl))]["n"],
        "nf_table": md_table(header, rows),
    }


def _linkage_table(lf: dict[str, float], la: dict[str, float]) -> str:
    rows = [
        [
            lab,
            f"{fx['b0']:.1f}",
            f"{fx['g0']:.2f}",
            f"{fx['stroke_mm']:.1f}",
            f"{fx['M_peak_deg']:.1f}",
            f"{fx['rod_max_deg']:.1f}",
            f"{fx['ph80']:.2f}",
            f"{fx['ph_peak']:.2f} at {fx['ph_peak_deg']:.1f} deg",
        ]
        for lab, fx in (("paper preset", lf), ("alternative", la))
    ]
    header = [
        "linkage",
        "b0 (deg)",
        "g0 (deg)",
        "stroke (mm)",
        "M peak (deg)",
        "largest rod angle (deg)",
        "holds 80 deg at (kPa gauge)",
        "holding-pressure peak (kPa gauge)",
    ]
    return md_table(header, rows)


def _sweep_row(label: str, c: Any) -> list[str]:
    r = c.result
    if r is None:
        return [label, "-", "-", "-", "-", "-", "-", "cannot run: " + (c.error or "")]
    mp = r.metrics["p2"]
    return [
        label,
        fmt(mp.settling_time_2pct, 3),
        fmt(mp.t63, 3),
        fmt(mp.rise_time, 3),
        f"{kpa_g(mp.final_value, c.params):.1f}",
        f"{float(r['theta'][-1]) / DEG:.1f}",
        f"{float(np.abs(r['v']).max()) * 1e3:.0f}",
        f"{float(r.t[-1]):g}",
    ]


def _sweep_table(sw: Sweeps) -> str:
    rows = []
    for st, unit_of in (
        (sw.d1, lambda c: f"d1 = {c.value * 1e3:g} mm, d2 = {c.params.d2 * 1e3:.3g} mm"),
        (sw.V, lambda c: f"V = {c.value * 1e6:g} mL"),
        (sw.T2, lambda c: f"T2 = {c.value - 273.15:g} degC"),
    ):
        rows += [_sweep_row(unit_of(c), c) for c in st.cases]
    header = [
        "case",
        "p2 2 % settling (s)",
        "p2 t63 (s)",
        "p2 rise 10-90 % (s)",
        "p2 final (kPa gauge)",
        "theta final (deg)",
        "peak piston speed (mm/s)",
        "run (s)",
    ]
    return md_table(header, rows)


def _sweep_values(sw: Sweeps) -> dict[str, Any]:
    T_spread, V_spread, d1_spread = checks.spreads(sw)
    return {
        "T_spread": T_spread,
        "V_spread": V_spread,
        "d1_spread": d1_spread,
        "sweep_table": _sweep_table(sw),
    }


def _closed_loop_row(lab: str, r: SimResult) -> tuple[list[str], tuple[bool, float, float, float, float]]:
    pm = linearize(r.params, 80 * DEG).margins(r.scenario.controller)["phase_margin_deg"]
    k = r.t >= r.t[-1] - 1.0
    th = r["theta"][k] / DEG
    mt = r.metrics["theta"]
    holds = bool(th.max() - th.min() < 0.5 and abs(th.mean() - 80.0) < 0.5)
    row = [
        lab,
        fmt(mt.settling_time_2pct, 3, "s") if holds else "none (limit cycle)",
        fmt(mt.overshoot_pct, 1, "%") if holds else "-",
        f"{th.min():.1f} .. {th.max():.1f} deg",
        fmt(pm, 1, "deg"),
        "holds 80 deg" if holds else "**limit cycle**",
    ]
    state = (holds, th.min(), th.max(), float(r["current"][k].min()), float(r["current"][k].max()))
    return row, state


def _closed_loop_values(cl: ClosedLoop) -> dict[str, Any]:
    cl_rows = []
    cl_state: dict[str, tuple[bool, float, float, float, float]] = {}
    for lab, r in cl.runs:
        row, cl_state[lab] = _closed_loop_row(lab, r)
        cl_rows.append(row)
    ok_cl = [lab for lab, st in cl_state.items() if st[0]]
    bad_cl = [lab for lab, st in cl_state.items() if not st[0]]
    cl_text = f"The default gains hold 80 deg in these cases: {' and '.join(ok_cl)}" + (
        "; "
        + "; ".join(
            f"{lab} swings between {cl_state[lab][1]:.1f} and {cl_state[lab][2]:.1f} deg, the current "
            f"between {cl_state[lab][3] * 1e3:.0f} and {cl_state[lab][4] * 1e3:.0f} mA"
            for lab in bad_cl
        )
        + ". A larger volume or a smaller orifice slows the pneumatic lag (the Eq. 8 time constant "
        "grows as V and as 1/d1^2 with n held) until the same PD gains no longer stabilise the "
        "unstable point at 80 deg: a limit cycle. Such cases need retuned gains."
        if bad_cl
        else "."
    )
    header = [
        "case",
        "theta 2 % settling",
        "overshoot",
        "theta over the last 1 s",
        "phase margin at 80 deg",
        "verdict",
    ]
    controller = cl.scenario.controller
    return {
        "cl_table": md_table(header, cl_rows),
        "cl_text": cl_text,
        "kp_ma": controller.kp * DEG * 1e3,
        "kd_ma": controller.kd * DEG * 1e3,
    }


def _linear_values(lin80: Any) -> dict[str, Any]:
    margins = lin80.margins()
    poles = lin80.poles()
    return {
        "pole_max": max(poles.real),
        "poles_text": ", ".join(
            f"{z.real:.3g}" + (f"{z.imag:+.3g}j" if abs(z.imag) > 1e-9 else "") for z in poles
        ),
        "phase_margin": fmt(margins["phase_margin_deg"], 1, "deg"),
        "gain_crossover": fmt(margins["gain_crossover_w"], 2, "rad/s"),
    }


def _effective_volume(grow: ServoParams, th_final: float) -> float:
    """The quasi-static effective volume of the growing chamber at the open-loop end point."""
    th_e = th_final * DEG
    h = 1e-4
    dp_dth = float(holding_pressure(th_e + h, grow) - holding_pressure(th_e - h, grow)) / (2 * h)
    dy_dth = float(y_of_theta(th_e + h, grow) - y_of_theta(th_e - h, grow)) / (2 * h)
    p2_e = float(holding_pressure(th_e, grow))
    return grow.V + grow.A1 * float(y_of_theta(th_e, grow)) + grow.n_poly * p2_e * grow.A1 * dy_dth / dp_dth


def _physical_values(ph: Physical, th_final: float) -> dict[str, Any]:
    phys_ts = [
        (lab, r.metrics["p2"].settling_time_2pct, r.metrics["p2"].t63, float(r["theta"][-1]) / DEG)
        for lab, r in ph.runs
    ]
    pcl = []
    for lab, r in ph.closed:
        k = r.t >= r.t[-1] - 1.0
        th = r["theta"][k] / DEG
        pcl.append((lab, r.metrics["theta"].settling_time_2pct, th.min(), th.max()))
    return {
        "phys_table": md_table(
            ["run", "p2 2 % settling (s)", "p2 t63 (s)", "theta at the end (deg)"],
            [[lab, fmt(a, 3), fmt(b, 3), f"{c:.1f}"] for lab, a, b, c in phys_ts],
        ),
        "ratio_ts_grow": ratio(phys_ts[1][1], phys_ts[0][1]),
        "ratio_t63_grow": ratio(phys_ts[1][2], phys_ts[0][2]),
        "ratio_ts_phys": ratio(phys_ts[2][1], phys_ts[0][1]),
        "ratio_t63_phys": ratio(phys_ts[2][2], phys_ts[0][2]),
        "veff_mL": _effective_volume(ph.grow, th_final) * 1e6,
        "n_poly": ph.grow.n_poly,
        "t_phys_cl": ph.closed[0][1].scenario.t_end,
        "pcl_text": "; ".join(
            f"{lab}: 2 % settling of theta {fmt(a, 3, 's')}, theta over the last 1 s {b:.1f} .. {c:.1f} deg"
            for lab, a, b, c in pcl
        ),
    }


# ---------------- Section 4.2, number by number ----------------
def _d1_fit_values() -> dict[str, Any]:
    f = d1_implied()
    rows = [
        [f"{d1 * 1e3:g}", f"{pct:+g}", f"{x:.4f}", f"{t:.4f}", f"{a:.4f}"] for d1, pct, x, t, a in f["points"]
    ]
    coeffs = [pt[4] for pt in f["points"]]
    law = [((D1_REF / d1) ** 2 - 1) * 100 for d1, *_ in f["points"]]
    return {
        "d1_fit_table": md_table(
            [
                "d1 (mm)",
                "published change (%)",
                "x = (1 mm / d1)^2",
                "implied time 0.632 s (1 + change) (s)",
                "t / x (s)",
            ],
            rows,
        ),
        "d1_a": f["a"],
        "d1_a_min": min(coeffs),
        "d1_a_max": max(coeffs),
        "d1_excess": f["excess_pct"],
        "d1_inv_factor": PAPER["response_time"] / f["a"],
        "d1_law_pcts": ", ".join(
            f"{pt[0] * 1e3:g} mm: {v:+.1f} %" for pt, v in zip(f["points"], law, strict=True)
        ),
    }


def _v_table(sw: Sweeps) -> str:
    rows = []
    for r in v_readings():
        c = next(c for c in sw.V.cases if math.isclose(c.value, r["V"]))
        rows.append(
            [
                f"{r['V'] * 1e6:g}",
                f"{r['inc']:g}",
                f"{r['over_base']:.3f}",
                f"{r['becomes']:.3f}",
                f"{r['over_25']:.3f}",
                f"{r['law']:.3f}",
                fmt(ts(c.result), 3),
            ]
        )
    header = [
        "V (mL)",
        '"increased by" (s)',
        "(a) 0.632 s + it (s)",
        "(b) it is the time (s)",
        "(c) 0.316 s + it (s)",
        "t ~ V: 0.632 s V / 50 mL (s)",
        "model (s)",
    ]
    return md_table(header, rows)


def _held_text(bl: Baseline) -> str:
    if bl.held is None:
        return (
            '**The load "compensated in advance".** The paper\'s words can be read as the load held '
            "at F(80 deg) = 35.2 N through the run. This model version has no option for that "
            "(`load_model`), so the page shows the dynamic study under the angle-dependent load only; "
            "the rows for the held load appear once the option exists. In the fixed isothermal "
            "chamber p2 does not feel the piston, so every response time above is the same under "
            "either reading; only the opening differs."
        )
    th = float(bl.held["theta"][-1]) / DEG
    return (
        '**The load "compensated in advance", both readings.** With the load held at F(80 deg) '
        f"(`load_model = held_at_target`) p2 settles in {fmt(ts(bl.held), 3, 's')} (angle-dependent "
        f"load: {fmt(ts(bl.run), 3, 's')}) and the plate ends at {th:.1f} deg after "
        f"{float(bl.held.t[-1]):g} s (angle-dependent: {float(bl.run['theta'][-1]) / DEG:.1f} deg). "
        "The held load is the reading that matches the paper's figures, whose openings reach 80 deg; "
        "the response times of p2 do not depend on the reading in the fixed chamber. "
        + _held_breakaway_text(bl)
        + _chamber_text(bl)
    )


def _held_breakaway_text(bl: Baseline) -> str:
    """The pressure at which the piston leaves its closed stop under a held load, computed."""
    p = bl.run.params
    f_held = float(load_force(PAPER["target_deg"] * DEG, p))
    p_held = (p.p0 * p.A01 + p.preload + f_held + p.Fc) / p.A1 - p.p0
    return (
        "Under a held load the piston leaves its closed stop only once p2 A1 exceeds the preload, "
        f"the held load F(80 deg) and the friction: ({p.preload:.2f} + {f_held:.1f} + {p.Fc:.2f}) N "
        f"/ {p.A1 * 1e6:.1f} mm^2 = {p_held / 1e3:.1f} kPa gauge, where the angle-dependent load "
        f"gives {(p.breakaway_pressure - p.p0) / 1e3:.1f} kPa gauge."
    )


def _chamber_text(bl: Baseline) -> str:
    if bl.adiabatic is None:
        return ""
    return (
        '\n\n**The chamber.** Section 2 says "the process is adiabatic", but Eq. 6 is isothermal '
        "(W = p2 V / (R T2) at a fixed T2). Filled adiabatically at the same fixed volume "
        f"(`chamber = adiabatic`, exponent k) p2 settles in {fmt(ts(bl.adiabatic), 3, 's')}, the "
        f"isothermal {fmt(ts(bl.run), 3, 's')} divided by k = 1.4: the paper's 0.632 s is the "
        "isothermal Eq. 6, which the paper preset keeps."
    )


def _published_values(bl: Baseline, sw: Sweeps) -> dict[str, Any]:
    t2 = t2_implied()
    runs = [c.result for st in (sw.d1, sw.V, sw.T2) for c in st.cases if c.result is not None]
    longer = sorted({float(r.t[-1]) for r in runs if float(r.t[-1]) > T_SWEEP})
    extend_text = (
        f"Each case runs {T_SWEEP:g} s; a case whose p2 is still moving at the end runs again, twice "
        f"as long, up to {T_EXTEND_MAX:g} s"
        + (f" (here: {', '.join(f'{t:g} s' for t in longer)})." if longer else " (no case needed it).")
    )
    return {
        "rule_text": RULE_TEXT,
        "extend_text": extend_text,
        "published_table": quoted_table(checks.published_rows(bl, sw)),
        "V_QUOTE": V_QUOTE,
        "v_table": _v_table(sw),
        "t2_times": ", ".join(f"{T - 273.15:g} degC: {t:.3f} s" for T, t, _ in t2),
        "t2_exponents": ", ".join(f"{m:.3f} ({T - 273.15:g} degC)" for T, _, m in t2),
        "t_base": fmt(ts(bl.run), 3, "s"),
        "held_text": _held_text(bl),
        **_d1_fit_values(),
    }


# ---------------- the report ----------------
def _default_workers(workers: int | None) -> int:
    if workers is None:
        return 2 if (os.cpu_count() or 1) > 1 else 1
    return workers


def reproduce(output_dir: str | Path = "docs", *, quick: bool = False, workers: int | None = None) -> Path:
    """Regenerate the validation report and its plots; return the path of ``validation.md``.

    Parameters
    ----------
    output_dir : path
        The report goes to ``output_dir/validation.md``, the plots to ``output_dir/validation/``.
    quick : bool
        Coarser output grids (for the test suite); the same studies and the same table.
    workers : int, optional
        Processes for the sweeps (default: 2 if the machine has more than one core, else 1).
    """
    out = Path(output_dir)
    fig_dir = out / "validation"
    fig_dir.mkdir(parents=True, exist_ok=True)
    workers = _default_workers(workers)
    npt = 301 if quick else 1201
    plt = pyplot()
    base = ServoParams()
    alt = ServoParams.with_values(base, **ALT_LINKAGE)

    figs = {
        "load": fig07_load(plt, base, alt, fig_dir),
        "torque_motor": fig08_torque_motor(plt, base, fig_dir),
        "flapper": fig09_flapper(plt, base, fig_dir),
        "actuator": fig10_actuator(plt, base, alt, fig_dir),
        "n_family": n_family(plt, base, fig_dir),
    }
    figs["baseline"], bl = baseline(plt, base, alt, npt, fig_dir)
    sweep_figs, sw = fig13_24_sweeps(plt, base, npt, workers, fig_dir)
    figs.update(sweep_figs)
    figs["closed_loop"], cl = closed_loop(plt, base, npt, fig_dir)
    figs["physical"], ph = physical_vs_paper(plt, base, cl.scenario, npt, fig_dir)

    lf, la, nff = linkage_facts(base), linkage_facts(alt), n_family_facts(base)
    lin80 = linearize(base, 80 * DEG)
    values = {
        "PAPER": PAPER,
        "T_BASE": T_BASE,
        "T_SWEEP": T_SWEEP,
        "T_ALT_LONG": T_ALT_LONG,
        "base": base,
        "lf": lf,
        "la": la,
        "figs": figs,
        "paper_table": checks_table(checks.paper_checks(base, alt, lf, la, nff, bl, sw)),
        "reference_table": md_table(
            ["quantity", "reference", "model"], checks.reference_rows(bl, lin80.eq8["tau"], cl)
        ),
        "link_table": _linkage_table(lf, la),
        **_static_values(base),
        **_baseline_values(base, alt, bl, lf),
        **_d1_025_values(sw.d1, lf["ph_peak"]),
        **_hot_values(base),
        **_n_family_values(nff),
        **_sweep_values(sw),
        **_published_values(bl, sw),
        **_closed_loop_values(cl),
        **_linear_values(lin80),
    }
    values.update(_physical_values(ph, values["th_final"]))
    path = out / "validation.md"
    path.write_text(render(values))
    return path
