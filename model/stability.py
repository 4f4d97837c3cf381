"""Loop stability: margins and the Nyquist count of the angle loop, and the stability map.

The loop
--------
The angle loop is ``L(s) = C(s) G(s)`` with ``G`` the whole-system linearisation from the coil
current to the angle (:func:`model.linearize.linearize`) and ``C = kp + ki / s + kd s`` the
controller's PID (the derivative acts on the measured angle, which gives the same loop gain).
``L`` is built in state space, exactly: the derivative of the angle is ``C A x + C B u``, and the
integral one more state, so ``L`` is proper and python-control's margins and Nyquist response apply
directly (:func:`loop_system`).

The plant is open-loop unstable at high openings (a pole near +2 1/s at 80 deg), so a Bode phase
margin alone does not say whether the loop is stable. :func:`loop_margins` counts the Nyquist
encirclements of -1 (``N``, counter-clockwise negative, python-control's convention) and the open
loop's right-half-plane poles ``P``: the closed loop has ``Z = N + P`` unstable poles, and it is
stable only when ``Z = 0`` (checked again against the closed loop's own poles).

The map
-------
:func:`map_cases` runs cases of a grid (parameters, or the gains ``controller.kp``,
``controller.ki``, ``controller.kd``) on the compiled path and gives each a ``class`` from the angle's
``settled`` and ``reason`` (:mod:`model.metrics`): ``settles``; ``limit_cycle`` (with its
``amplitude``); ``saturates`` (``saturated``); ``still_moving``; ``on_stop``; ``cannot_hold`` (the
static check refuses the target: no current holds it, with the reason; any other model error is a
row with ``ok = false`` and the error). Each row carries its
``settling_time`` (null unless it settles) and ``amplitude`` (null unless it limit-cycles).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import control as ct
import numpy as np
from numpy.typing import NDArray

from .params import ServoParams, error_line
from .scenario import COMPILED_METHOD, Controller, Scenario
from .system import ModelError, feedforward_current, load_compiled, simulate

W_LIMITS = (1e-3, 1e6)  # rad/s: the Nyquist contour's frequency range (the fast pole sits near 5e3)
CLASSES = ("settles", "limit_cycle", "saturates", "still_moving", "on_stop", "cannot_hold")
GAIN_NAMES = ("controller.kp", "controller.ki", "controller.kd")
_CLASS_OF_REASON = {
    None: "settles",
    "limit_cycle": "limit_cycle",
    "saturated": "saturates",
    "still_moving": "still_moving",
    "on_stop": "on_stop",
}


def loop_system(
    A: NDArray[np.float64], B: NDArray[np.float64], c_theta: NDArray[np.float64], controller: Controller
) -> ct.StateSpace:
    """``L = C(s) G(s)`` in state space: G = (A, B, c_theta, 0) from current to angle, C the PID.

    States: the plant's, then the integral of the angle when ``ki > 0``. A gain schedule has no
    one loop: pass its gains at the operating point (``controller.at(theta)``); a controller that
    still holds a schedule is refused (its scalar gains are not the ones that act).
    """
    if controller.schedule is not None:
        raise ValueError("loop_system: a scheduled controller has no one loop; pass controller.at(theta)")
    n = A.shape[0]
    c = c_theta.reshape(1, n)
    cab = float((c @ B)[0, 0])  # the angle's direct response to the current (0 for this plant)
    row = controller.kp * c + controller.kd * (c @ A)
    if controller.ki > 0:
        AL = np.block([[A, np.zeros((n, 1))], [c, np.zeros((1, 1))]])
        BL = np.vstack([B, [[0.0]]])
        CL = np.hstack([row, [[controller.ki]]])
    else:
        AL, BL, CL = A, B, row
    return ct.ss(AL, BL, CL, [[controller.kd * cab]])


def closed_loop_poles(
    A: NDArray[np.float64], B: NDArray[np.float64], c_theta: NDArray[np.float64], controller: Controller
) -> NDArray[np.complex128]:
    """The poles of the loop closed by unit negative feedback (``1 + L = 0``)."""
    L = loop_system(A, B, c_theta, controller)
    d = float(np.asarray(L.D)[0, 0])
    # u = -(C_L x_L + D_L u)  ->  u = -C_L x_L / (1 + D_L)
    a_cl = np.asarray(L.A) - np.asarray(L.B) @ np.asarray(L.C) / (1.0 + d)
    return np.linalg.eigvals(a_cl)


def _db(x: float) -> float | None:
    return None if not math.isfinite(x) or x <= 0 else float(20.0 * math.log10(x))


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def loop_margins(
    A: NDArray[np.float64],
    B: NDArray[np.float64],
    c_theta: NDArray[np.float64],
    controller: Controller,
    w: Any = None,
) -> dict[str, Any]:
    """Margins of the angle loop from python-control, and the Nyquist stability check.

    ``gain_margin_db``: how far the loop gain may grow (positive) or fall (negative, the lower
    margin of a loop around an unstable pole) before the phase crossover touches -1; null without
    a phase crossover up to 1e6 rad/s. ``phase_margin_deg``: at the first gain crossover (null without one).
    ``stability_margin``: the least distance from ``L(jw)`` to -1 over ``w`` (default 1e-3 ..
    1e6 rad/s). ``encirclements`` (N), ``open_loop_unstable`` (P), ``closed_loop_unstable``
    (Z = N + P) and ``stable`` (Z = 0 and no closed-loop pole in the right half plane).
    """
    L = loop_system(A, B, c_theta, controller)
    gm, pm, _sm, wpc, wgc, _wms = ct.stability_margins(L)
    w = np.logspace(-3, 6, 4000) if w is None else np.asarray(w, dtype=float)
    resp = L.frequency_response(w)
    h = np.asarray(resp.complex).reshape(-1)
    sm = float(np.min(np.abs(1.0 + h)))
    p_ol = int(np.count_nonzero(np.real(np.linalg.eigvals(A)) > 0))
    nyq = ct.nyquist_response(L, omega_limits=W_LIMITS, warn_encirclements=False, warn_nyquist=False)
    n_enc = int(nyq.count)
    z_cl = n_enc + p_ol
    poles = closed_loop_poles(A, B, c_theta, controller)
    rhp = int(np.count_nonzero(np.real(poles) > 0))
    # a crossover past the contour's range (python-control finds the phase's approach to -180 deg
    # near 1e9 rad/s, far beyond the model's fast pole) is no margin of this model: null
    pc_in = math.isfinite(float(wpc)) and float(wpc) <= W_LIMITS[1]
    gc_in = math.isfinite(float(wgc)) and float(wgc) <= W_LIMITS[1]
    return {
        "gain_margin_db": _db(float(gm)) if pc_in else None,
        "phase_crossover_w": float(wpc) if pc_in else None,
        "phase_margin_deg": _finite(float(pm)) if gc_in else None,
        "gain_crossover_w": float(wgc) if gc_in else None,
        "stability_margin": sm,
        "encirclements": n_enc,
        "open_loop_unstable": p_ol,
        "closed_loop_unstable": z_cl,
        "closed_loop_poles_re_max": float(np.max(np.real(poles))),
        "stable": bool(z_cl == 0 and rhp == 0),
    }


# --- the stability map --------------------------------------------------------------------------


def _class_of(r: Any) -> dict[str, Any]:
    m = r.metrics["theta"]
    cls = _CLASS_OF_REASON.get(m.reason, m.reason)
    amp = m.detail.get("amplitude") if m.reason == "limit_cycle" and m.detail else None
    return {
        "class": cls,
        "settling_time": m.settling_time_2pct if m.settled else None,
        "amplitude": amp,
        "reason": m.reason,
        "overshoot_pct": m.overshoot_pct,
    }


def _split(case: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, float]]:
    params = {k: v for k, v in case.items() if not k.startswith("controller.")}
    gains = {k.split(".", 1)[1]: float(v) for k, v in case.items() if k.startswith("controller.")}
    return params, gains


def map_cases(
    base: Mapping[str, Any] | ServoParams,
    cases: Sequence[Mapping[str, Any]],
    scenario: Mapping[str, Any] | Scenario,
    hold: Sequence[str] = (),
    with_series: bool = False,
) -> list[dict[str, Any]]:
    """One classified row per case (the signature of :func:`model.batch.run_cases`, so a job's
    runner sends map batches as it sends any). A case's names are parameters or
    ``controller.kp`` / ``controller.ki`` / ``controller.kd`` (SI). Never raises for a bad case:
    a target no current holds is ``cannot_hold`` with the reason; any other error ``ok = False``.
    Runs are not extended (a map shows what the scenario's ``t_end`` shows)."""
    from .sweeps import apply_case

    base_p = base if isinstance(base, ServoParams) else ServoParams(**base)
    sc = scenario if isinstance(scenario, Scenario) else Scenario(**scenario)
    if sc.solver.method == COMPILED_METHOD:
        load_compiled()
    rows = []
    for case in cases:
        row: dict[str, Any] = {**case}
        params_case, gains = _split(case)
        p, s = base_p, sc
        try:
            p = apply_case(base_p, params_case, hold)
            row.update({"d2": p.d2, "n": p.n} if "n" in hold else {})
            if gains:  # a case's gains replace a gain schedule (the scalar gains act)
                ctrl = Controller(**{**sc.controller.model_dump(), "schedule": None, **gains})
                s = sc.model_copy(update={"controller": ctrl})
            r = simulate(p, s)
            row.update(ok=True, error=None, **_class_of(r))
            if with_series:
                row["series"] = {"t": r.t.tolist(), **{k: v.tolist() for k, v in r.series.items()}}
        except ModelError as exc:
            refused = _refused_by_static_check(p, s)
            err = error_line(exc)
            row.update(
                ok=refused, error=None if refused else err, reason=err, settling_time=None, amplitude=None
            )
            row["class"] = "cannot_hold" if refused else None
        except ValueError as exc:
            row.update(ok=False, error=error_line(exc), settling_time=None, amplitude=None)
            row["class"] = None
        rows.append(row)
    return rows


def _refused_by_static_check(p: ServoParams, sc: Scenario) -> bool:
    """No current within 0 .. i_max holds the scenario's target (the check of make_context)."""
    return bool(sc.law.has_target and np.isnan(float(feedforward_current(sc.target, p))))


def _map_batch(task: tuple[Any, ...]) -> list[dict[str, Any]]:
    return map_cases(*task)


def check_names(names: Sequence[str]) -> None:
    """Each varied name a parameter of ServoParams or one of :data:`GAIN_NAMES`."""
    for name in names:
        if name not in ServoParams.model_fields and name not in GAIN_NAMES:
            raise ValueError(
                f"vary {name}: not a parameter nor a gain ({', '.join(GAIN_NAMES)}); see `apu-servo params`"
            )


def stability_map(
    base: ServoParams,
    scenario: Scenario,
    cases: Sequence[Mapping[str, Any]],
    *,
    hold: Sequence[str] = (),
    workers: int = 1,
) -> list[dict[str, Any]]:
    """Classify every case (:func:`map_cases`), in batches over ``workers`` processes
    (:func:`model.batch.pool_map`); one row per case, in order, with its ``case`` index."""
    from .batch import batch_size, batches, pool_map

    check_names(list(cases[0]) if cases else [])
    base_d, scen_d = base.model_dump(), scenario.model_dump()
    size = batch_size(len(cases), workers)
    tasks = [(base_d, chunk, scen_d, tuple(hold), False) for chunk in batches([dict(c) for c in cases], size)]
    if workers > 1 and cases:
        map_cases(base, cases[:1], scenario, hold)  # load the compiled path once, before the fork
    rows = [row for batch in pool_map(_map_batch, tasks, workers, chunksize=1) for row in batch]
    for k, row in enumerate(rows):
        row["case"] = k
    return rows


def grid(vary: Mapping[str, Sequence[Any]]) -> list[dict[str, float]]:
    """Every combination of the values in ``vary`` (SI, or strings with units), whose names are
    parameters or gains (:data:`GAIN_NAMES`, in A/rad, A/(rad s), A s/rad)."""
    import itertools

    from .params import field_meta
    from .sweeps import grid_cases
    from .units import UnitError, to_si

    check_names(list(vary))
    values: dict[str, list[float]] = {}
    for name, vs in vary.items():
        if not vs:
            raise ValueError(f"vary {name} has no values")
        if name in GAIN_NAMES:
            unit = field_meta(Controller, name.split(".", 1)[1])["unit"]
            try:
                values[name] = [to_si(v, unit) for v in vs]
            except UnitError as exc:
                raise ValueError(f"{name}: {exc}") from None
        else:
            values[name] = [c[name] for c in grid_cases({name: vs})]
    names = list(values)
    return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*values.values())]
