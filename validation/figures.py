"""One function per paper figure: each computes its data, draws its figure into ``fig_dir`` and
returns the figure's file name (and the data the report's checks and prose read)."""

from __future__ import annotations

import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from model import Scenario, ServoParams, SimResult
from model.actuator import static_opening
from model.flow import static_pressure
from model.static import N_FAMILY, actuator_curve, flapper_curve, torque_motor_curve
from model.static import n_family as n_family_curves
from model.sweeps import PAPER_STUDIES, apply_case
from model.torque_motor import gap

from .facts import kpa_g, linkage_facts
from .paper import DEG, PAPER, T_ALT_LONG, T_BASE, T_PHYS, T_SWEEP
from .plots import save, sweep_figure, time_panels
from .studies import Study, run, sweep_study


# ---------------- static: Figs. 7-10 and the n-family ----------------
def fig08_torque_motor(plt: Any, base: ServoParams, fig_dir: Path) -> str:
    tm = torque_motor_curve(base)
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    i_ma = tm.columns["current"] * 1e3
    ax[0].plot(i_ma, tm.columns["xc"] * 1e3, label="baffle displacement xc (Eq. 1)")
    ax[0].set_xlabel("current i (mA)")
    ax[0].set_ylabel("xc (mm)")
    ax[0].legend()
    ax[1].plot(i_ma, tm.columns["gap"] * 1e3, color="C1", label="gap x1 = lc0 - xc")
    ax[1].set_xlabel("current i (mA)")
    ax[1].set_ylabel("gap x1 (mm)")
    ax[1].legend()
    fig.suptitle("Fig. 8: torque motor characteristic")
    return save(fig, fig_dir / "fig08_torque_motor.png")


def fig09_flapper(plt: Any, base: ServoParams, fig_dir: Path) -> str:
    fl = flapper_curve(base, n=201)
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    ax[0].plot(fl.columns["gap"] * 1e3, kpa_g(fl.columns["p2_of_gap"], base), label=f"n = {base.n:.2f}")
    ax[0].set_xlabel("gap x1 (mm)")
    ax[0].set_ylabel("static p2 (kPa gauge)")
    ax[0].legend()
    ax[1].plot(fl.columns["current"] * 1e3, kpa_g(fl.columns["p2_of_current"], base), color="C1")
    ax[1].axhline(kpa_g(base.breakaway_pressure, base), color="k", ls=":", lw=0.8, label="breakaway")
    ax[1].set_xlabel("current i (mA)")
    ax[1].set_ylabel("static p2 (kPa gauge)")
    ax[1].legend()
    fig.suptitle("Fig. 9: flapper valve, static chamber pressure (Q1 = Q2)")
    return save(fig, fig_dir / "fig09_flapper.png")


def fig10_actuator(plt: Any, base: ServoParams, alt: ServoParams, fig_dir: Path) -> str:
    ac = actuator_curve(base, n=361)
    ac_alt = actuator_curve(alt, n=361)
    th_deg = ac.columns["theta"] / DEG
    p_grid = np.linspace(base.p0, base.p0 + 80e3, 401)
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    ax[0].plot(kpa_g(p_grid, base), static_opening(p_grid, base) / DEG, label=f"b0 = {base.b0 / DEG:.0f} deg")
    ax[0].plot(
        kpa_g(p_grid, alt), static_opening(p_grid, alt) / DEG, ls="--", label=f"b0 = {alt.b0 / DEG:.0f} deg"
    )
    ax[0].set_xlabel("chamber pressure p2 (kPa gauge)")
    ax[0].set_ylabel("static opening theta (deg)")
    ax[0].set_title("opening reached from the closed stop")
    ax[0].legend()
    ax[1].plot(th_deg, kpa_g(ac.columns["p2"], base), label=f"b0 = {base.b0 / DEG:.0f} deg (paper preset)")
    ax[1].plot(th_deg, kpa_g(ac_alt.columns["p2"], alt), ls="--", label=f"b0 = {alt.b0 / DEG:.0f} deg")
    ax[1].axhspan(
        PAPER["top_lo_kpa"], PAPER["top_hi_kpa"], color="C3", alpha=0.15, label="hot test 61-63 kPa"
    )
    ax[1].axvline(80, color="k", ls=":", lw=0.8)
    ax[1].set_xlabel("opening theta (deg)")
    ax[1].set_ylabel("holding pressure p2 (kPa gauge)")
    ax[1].set_title("pressure that holds the plate (no friction)")
    ax[1].legend(loc="lower right")
    fig.suptitle("Fig. 10: actuator static characteristic")
    return save(fig, fig_dir / "fig10_actuator.png")


def fig07_load(plt: Any, base: ServoParams, alt: ServoParams, fig_dir: Path) -> str:
    ac = actuator_curve(base, n=361)
    ac_alt = actuator_curve(alt, n=361)
    th_deg = ac.columns["theta"] / DEG
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    ax[0].plot(th_deg, ac.columns["F"], label="F(theta), Eq. 12 fit")
    ax[0].axvline(80, color="k", ls=":", lw=0.8)
    ax[0].set_xlabel("opening theta (deg)")
    ax[0].set_ylabel("load force on the piston F (N)")
    ax[0].legend()
    ax[1].plot(th_deg, ac.columns["M"], label=f"b0 = {base.b0 / DEG:.0f} deg, g0 = {base.g0 / DEG:.2f} deg")
    ax[1].plot(
        th_deg,
        ac_alt.columns["M"],
        ls="--",
        label=f"b0 = {alt.b0 / DEG:.0f} deg, g0 = {alt.g0 / DEG:.1f} deg",
    )
    ax[1].axvline(PAPER["M_peak_deg"], color="C3", ls=":", lw=1, label="measured M peak")
    ax[1].set_xlabel("opening theta (deg)")
    ax[1].set_ylabel("aerodynamic torque M = F dy/dtheta (N m)")
    ax[1].legend()
    fig.suptitle("Fig. 7: aerodynamic load")
    return save(fig, fig_dir / "fig07_load.png")


def n_family(plt: Any, base: ServoParams, fig_dir: Path) -> str:
    nf = n_family_curves(base, n=201)
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
    i_grid = np.linspace(0.0, base.i_max, 201)
    for j, nn in enumerate(N_FAMILY):
        key = f"p2_n{nn:g}"
        q = base.with_n(nn)
        lab = f"n = {nn:g} (d2 = {q.d2 * 1e3:.2f} mm)"
        ax[0].plot(nf.columns["gap"] * 1e3, kpa_g(nf.columns[key], base), color=f"C{j}", label=lab)
        ax[1].plot(i_grid * 1e3, kpa_g(static_pressure(gap(i_grid, q), q), q), color=f"C{j}", label=lab)
    lf = linkage_facts(base)
    for a in ax:
        a.axhline(kpa_g(base.breakaway_pressure, base), color="k", ls=":", lw=0.8)
        a.axhline(lf["ph_peak"], color="k", ls="--", lw=0.8)
        a.set_ylabel("static p2 (kPa gauge)")
    ax[0].set_xlabel("gap x1 (mm)")
    ax[1].set_xlabel("current i (mA)")
    ax[0].legend(fontsize=7)
    ax[1].set_title("dotted: breakaway; dashed: peak holding pressure", fontsize=8)
    fig.suptitle("Flapper valve for several throttling ratios n (d1 fixed, d2 scaled)")
    return save(fig, fig_dir / "n_family.png")


# ---------------- dynamic: the baseline, Figs. 13-24 ----------------
def open_loop_step(t_end: float = T_BASE) -> Scenario:
    """The paper's dynamic study: the feed-forward step to 80 deg from an unpressurised start."""
    return Scenario(kind="feedforward_step", target=80 * DEG, t_end=t_end)


@dataclass
class Baseline:
    """The open-loop step with the paper preset and with the alternative linkage (also long); with
    the load held at F(80 deg) when the model has ``load_model`` (None otherwise)."""

    run: SimResult
    alt_run: SimResult
    alt_long: SimResult
    held: SimResult | None = None
    adiabatic: SimResult | None = None  # the fixed volume filled adiabatically (Section 2's words)


def has_held_load() -> bool:
    """Whether the model has the option ``load_model`` (``held_at_target``: the load held at
    F(theta_target), one reading of the paper's "compensated in advance")."""
    return "load_model" in ServoParams.model_fields


def baseline(plt: Any, base: ServoParams, alt: ServoParams, npt: int, fig_dir: Path) -> tuple[str, Baseline]:
    sc_ff = open_loop_step()
    base_run = run(base, sc_ff, npt)
    alt_run = run(alt, sc_ff, npt)
    held = None
    if has_held_load():
        held_p = ServoParams.with_values(base, load_model="held_at_target")
        held = run(held_p, sc_ff.model_copy(update={"t_end": T_SWEEP}), npt)
    curves: list[tuple[str, SimResult, dict[str, Any]]] = [
        (
            f"paper preset (b0 = {base.b0 / DEG:.0f} deg, g0 = {base.g0 / DEG:.2f} deg)",
            base_run,
            {"lw": 1.6},
        ),
        (f"b0 = {alt.b0 / DEG:.0f} deg, g0 = {alt.g0 / DEG:.1f} deg", alt_run, {"lw": 1.2, "ls": "--"}),
    ]
    if held is not None:
        curves.append(("paper preset, load held at F(80 deg)", held, {"lw": 1.2, "ls": ":"}))
    fig = time_panels(
        plt,
        curves,
        "Baseline: feed-forward step to 80 deg, open loop (the paper's dynamic study)",
        T_BASE,
        hlines={"theta": 80.0},
    )
    name = save(fig, fig_dir / "baseline.png", layout=False)
    alt_long = run(alt, sc_ff.model_copy(update={"t_end": T_ALT_LONG}), npt)
    adiabatic = None
    if "adiabatic" in typing.get_args(ServoParams.model_fields["chamber"].annotation):
        adiabatic = run(ServoParams.with_values(base, chamber="adiabatic"), sc_ff, npt)
    return name, Baseline(base_run, alt_run, alt_long, held, adiabatic)


@dataclass
class Sweeps:
    """The paper's three studies (values of :data:`model.sweeps.PAPER_STUDIES`), open loop."""

    d1: Study
    V: Study
    T2: Study


def _study(base: ServoParams, name: str, label: Any, npt: int, workers: int) -> Study:
    spec = PAPER_STUDIES[name]
    return sweep_study(
        base, name, spec["values"], label, list(spec["hold"]), npt, workers, open_loop_step(T_SWEEP)
    )


def fig13_24_sweeps(
    plt: Any, base: ServoParams, npt: int, workers: int, fig_dir: Path
) -> tuple[dict[str, str], Sweeps]:
    """Figs. 13-16 (d1 with n held), 17-20 (V) and 21-24 (T2): one figure per study."""
    d1 = _study(base, "d1", lambda v: f"d1 = {v * 1e3:g} mm", npt, workers)
    V = _study(base, "V", lambda v: f"V = {v * 1e6:g} mL", npt, workers)
    T2 = _study(base, "T2", lambda v: f"T2 = {v - 273.15:g} degC", npt, workers)
    for c in d1.cases:
        c.label += f", d2 = {c.params.d2 * 1e3:.3g} mm"
        if c.result is None:
            # the plot shows what the valve does at its lowest pressure (0 mA): it cannot hold 80 deg
            c.substitute = run(c.params, Scenario(kind="current_step", current=0.0, t_end=T_SWEEP), npt)
            c.substitute_label = c.label + " (80 deg unreachable: 0 mA shown)"
    t_d1 = max(float(c.result.t[-1]) if c.result is not None else T_SWEEP for c in d1.cases)
    figs = {
        "d1": sweep_figure(
            plt,
            d1,
            "Figs. 13-16: orifice d1 with n held at 0.94 (d2 scaled)",
            t_d1,
            fig_dir / "fig13_16_d1.png",
        ),
        "V": sweep_figure(plt, V, "Figs. 17-20: chamber volume V", 3.0, fig_dir / "fig17_20_V.png"),
        "T2": sweep_figure(
            plt, T2, "Figs. 21-24: gas temperature T2 (T0 follows)", 3.0, fig_dir / "fig21_24_T2.png"
        ),
    }
    return figs, Sweeps(d1, V, T2)


# ---------------- extensions: closed loop, physical preset ----------------
@dataclass
class ClosedLoop:
    scenario: Scenario
    runs: list[tuple[str, SimResult]]


def closed_loop(plt: Any, base: ServoParams, npt: int, fig_dir: Path) -> tuple[str, ClosedLoop]:
    """The closed-loop angle_step with the default gains, for the preset and slower pneumatics."""
    sc_cl = Scenario(kind="angle_step", target=80 * DEG, t_end=4.0)
    cl_cases = [
        ("paper preset", base),
        ("V = 75 mL", ServoParams.with_values(base, V=75e-6)),
        ("V = 125 mL", ServoParams.with_values(base, V=125e-6)),
        ("d1 = 0.5 mm, n held", apply_case(base, {"d1": 0.5e-3}, ["n"])),
    ]
    cl_runs = [(lab, run(p, sc_cl, npt)) for lab, p in cl_cases]
    fig = time_panels(
        plt,
        [(lab, r, {"lw": 1.4}) for lab, r in cl_runs],
        "Closed loop (angle_step to 80 deg, PD + feed-forward, default gains)",
        4.0,
        keys=("theta", "p2", "current", "v"),
        hlines={"theta": 80.0},
    )
    return save(fig, fig_dir / "closed_loop.png", layout=False), ClosedLoop(sc_cl, cl_runs)


@dataclass
class Physical:
    grow: ServoParams
    runs: list[tuple[str, SimResult]]
    closed: list[tuple[str, SimResult]]


def physical_vs_paper(
    plt: Any, base: ServoParams, sc_cl: Scenario, npt: int, fig_dir: Path
) -> tuple[str, Physical]:
    """The open-loop step in the paper's fixed chamber against one that grows with the stroke."""
    sc_phys = open_loop_step(T_PHYS)
    phys = ServoParams.preset("physical")
    grow = ServoParams.with_values(base, chamber="polytropic")
    phys_runs = [
        ("paper (fixed 50 mL, isothermal)", run(base, sc_phys, npt)),
        ("paper + growing volume (polytropic 1.4)", run(grow, sc_phys, npt)),
        ("physical preset (all extensions)", run(phys, sc_phys, npt)),
    ]
    fig = time_panels(
        plt,
        [(lab, r, {"lw": 1.4}) for lab, r in phys_runs],
        "Feed-forward step to 80 deg: the paper's fixed chamber against a chamber that grows with the stroke",
        T_PHYS,
    )
    name = save(fig, fig_dir / "physical_vs_paper.png", layout=False)
    phys_cl = [
        ("paper", run(base, sc_cl.model_copy(update={"t_end": 8.0}), npt)),
        ("physical", run(phys, sc_cl.model_copy(update={"t_end": 8.0}), npt)),
    ]
    return name, Physical(grow, phys_runs, phys_cl)
