"""Controller tuning: PD (or PID) gains that meet a spec at an operating point, and a gain schedule.

The method, at a setpoint ``target``:

1. Linearise the whole system there (:func:`model.linearize.linearize`; the plant is open-loop
   unstable above about 60 deg).
2. Screen a log grid of gains (kp 0.25 .. 32 mA/deg, kd 0.02 .. 4 mA s/deg; for a PID also
   ki = kp times 0.2, 0.5 or 1 1/s): keep those whose closed loop is stable (its poles) and whose
   phase margin (python-control) meets the spec.
3. Verify each survivor on the nonlinear model (the compiled path): the closed-loop step
   (``angle_step``) from the scenario's start to ``target``. A step passes when the angle settles
   (no limit cycle, no saturation, not still moving: :mod:`model.metrics`), the current does not
   touch a limit after the angle settled (no saturation chatter), and the settling time and
   overshoot meet the spec. The fastest passing step wins.
4. Report the winner's margins with the Nyquist check (:func:`model.stability.loop_margins`:
   the encirclements of -1 against the open loop's unstable poles, not the Bode margin alone).

When no gain passes every item, the fastest step that settles without chatter is returned with
``meets_spec = false`` and the items it misses; when none settles, ``gains`` is null with the
reason. Gains are SI: A/rad, A/(rad s), A s/rad.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import control as ct
import numpy as np

from .linearize import linearize
from .params import DEG, ServoParams
from .scenario import Controller, Scenario
from .stability import closed_loop_poles, loop_margins, loop_system
from .system import ModelError, simulate
from .units import UnitError, to_si

Form = Literal["pd", "pid"]
KP_RANGE = (0.25e-3 / DEG, 32e-3 / DEG)  # A/rad
KD_RANGE = (0.02e-3 / DEG, 4e-3 / DEG)  # A s/rad
KI_RATIOS = (0.2, 0.5, 1.0)  # 1/s: ki = ratio * kp for a PID
GRID = 16  # points per gain axis
MAX_VERIFY = 96  # nonlinear steps per tuning at most


@dataclass(frozen=True)
class Spec:
    """What the tuned loop must meet (SI): phase margin (rad), settling time (s, 2 % band, from the
    step), overshoot (a fraction of the change)."""

    phase_margin: float = 45 * DEG
    settling: float = 1.0
    overshoot: float = 0.05

    def to_dict(self) -> dict[str, float]:
        return {
            "phase_margin_deg": self.phase_margin / DEG,
            "settling": self.settling,
            "overshoot_pct": 100 * self.overshoot,
        }


_SPEC_FIELDS = {
    "phase_margin": ("rad", 0.0, 90 * DEG, "0 .. 90 deg"),
    "settling": ("s", 1e-3, 60.0, "0.001 .. 60 s"),
    "overshoot": ("1", 0.0, 1.0, "0 .. 100 %"),
}


def parse_spec(spec: str | Mapping[str, Any] | None) -> Spec:
    """A :class:`Spec` from ``"phase_margin=45deg,settling=1s,overshoot=5%"`` or a mapping of
    the same names (SI numbers or strings with units); unnamed items keep their defaults."""
    if spec is None:
        return Spec()
    items: dict[str, Any]
    if isinstance(spec, str):
        items = {}
        for part in (x.strip() for x in spec.split(",")):
            if not part:
                continue
            if "=" not in part:
                raise ValueError(f"spec {part!r}: expected NAME=VALUE, e.g. phase_margin=45deg")
            k, v = part.split("=", 1)
            items[k.strip()] = v.strip()
    else:
        items = dict(spec)
    out: dict[str, float] = {}
    for name, value in items.items():
        if name not in _SPEC_FIELDS:
            raise ValueError(f"spec.{name} is not known; allowed: {', '.join(_SPEC_FIELDS)}")
        unit, lo, hi, text = _SPEC_FIELDS[name]
        try:
            x = to_si(value, unit)
        except UnitError as exc:
            raise ValueError(f"spec.{name}: {exc}") from None
        if not (math.isfinite(x) and lo <= x <= hi):
            raise ValueError(f"spec.{name} = {value!r} is outside the allowed range {text}")
        out[name] = x
    return Spec(**out)


def _candidates(lin: Any, spec: Spec, form: Form) -> list[tuple[Controller, float]]:
    """The grid's gains whose closed loop is stable and whose phase margin meets the spec, with it."""
    c_theta = lin.C[lin.outputs.index("theta")]
    out = []
    ratios = KI_RATIOS if form == "pid" else (0.0,)
    for kp in np.geomspace(*KP_RANGE, GRID):
        for kd in np.geomspace(*KD_RANGE, GRID):
            for ratio in ratios:
                c = Controller(kp=float(kp), ki=float(ratio * kp), kd=float(kd))
                if np.max(np.real(closed_loop_poles(lin.A, lin.B, c_theta, c))) >= 0:
                    continue
                pm = float(ct.stability_margins(loop_system(lin.A, lin.B, c_theta, c))[1])
                if math.isfinite(pm) and pm >= spec.phase_margin / DEG:
                    out.append((c, pm))
    return out


def _chatter(r: Any, p: ServoParams, t_settled: float | None) -> int:
    """How many times the current reaches a limit (0 or i_max) after the angle settled."""
    i = r.series["current"]
    tol = 1e-6 * p.i_max
    at = (i <= tol) | (i >= p.i_max - tol)
    after = r.t >= (r.scenario.t_step + (t_settled or 0.0))
    a = at & after
    return int(np.count_nonzero(a[1:] & ~a[:-1]) + int(a[0] if a.size else 0))


def verify(p: ServoParams, sc: Scenario, controller: Controller, spec: Spec | None = None) -> dict[str, Any]:
    """The nonlinear closed-loop step of ``sc`` with ``controller``: the angle's metrics, the
    saturation chatter count, whether it passes (settles, no chatter) and the spec items it misses."""
    s = sc.model_copy(update={"controller": controller})
    r = simulate(p, s)
    m = r.metrics["theta"]
    ts = m.settling_time_2pct if m.settled else None
    chatter = _chatter(r, p, ts) if m.settled else None
    misses = []
    if spec is not None:
        if ts is None or ts > spec.settling:
            misses.append("settling")
        if m.overshoot_pct is None or m.overshoot_pct > 100 * spec.overshoot:
            misses.append("overshoot")
    return {
        "metrics": m.to_dict(),
        "saturation_chatter": chatter,
        "settles": bool(m.settled and chatter == 0),
        "misses": misses,
        "result": r,
    }


def _scenario(target: float, scenario: Scenario | Mapping[str, Any] | None) -> Scenario:
    base = scenario.model_dump() if isinstance(scenario, Scenario) else dict(scenario or {})
    base.update(kind="angle_step", target=target, profile=None)
    return Scenario(**base)


def tune(
    p: ServoParams,
    target: float,
    spec: Spec | None = None,
    *,
    form: Form = "pd",
    scenario: Scenario | Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Gains for the closed-loop step to ``target`` (rad) that meet ``spec`` (see the module).

    Returns ``{"target", "form", "spec", "gains": {"kp", "ki", "kd"} | None, "meets_spec",
    "misses", "margins", "verification": {"metrics", "saturation_chatter"}, "screened",
    "verified", "reason"}``; ``scenario`` gives the run's other settings (t_end, start, solver).
    Raises :class:`ModelError` when no current holds ``target`` (the static check).
    """
    spec = spec or Spec()
    lin = linearize(p, target)
    sc = _scenario(target, scenario)
    cands = _candidates(lin, spec, form)
    order = sorted(cands, key=lambda cp: -cp[1])  # the most robust first, if the cap bites
    if len(order) > MAX_VERIFY:
        order = [order[int(j)] for j in np.linspace(0, len(order) - 1, MAX_VERIFY)]
    best: tuple[tuple[int, float], Controller, dict[str, Any]] | None = None
    for c, _pm in order:
        v = verify(p, sc, c, spec)
        if not v["settles"]:
            continue
        key = (len(v["misses"]), float(v["metrics"]["settling_time_2pct"]))
        if best is None or key < best[0]:
            best = (key, c, v)
    out: dict[str, Any] = {
        "target": target,
        "form": form,
        "spec": spec.to_dict(),
        "screened": len(cands),
        "verified": len(order),
    }
    if best is None:
        why = (
            "no gain on the grid gives a stable loop with the phase margin asked"
            if not cands
            else "no gain that meets the phase margin settles on the nonlinear step"
        )
        return {**out, "gains": None, "meets_spec": False, "misses": ["settles"], "margins": None,
                "verification": None, "reason": why}  # fmt: skip
    _key, c, v = best
    c_theta = lin.C[lin.outputs.index("theta")]
    margins = loop_margins(lin.A, lin.B, c_theta, c)
    return {
        **out,
        "gains": {"kp": c.kp, "ki": c.ki, "kd": c.kd},
        "meets_spec": not v["misses"] and bool(margins["stable"]),
        "misses": v["misses"] + ([] if margins["stable"] else ["nyquist"]),
        "margins": margins,
        "verification": {"metrics": v["metrics"], "saturation_chatter": v["saturation_chatter"]},
        "reason": None,
    }


def reachable_setpoints(p: ServoParams, count: int = 6) -> list[float]:
    """``count`` setpoints (rad) evenly over the openings a current can hold (the static check,
    probed each degree strictly inside the travel)."""
    held = []
    for deg in range(1, int(p.theta_max / DEG) + 1):
        th = deg * DEG
        if th >= p.theta_max:
            break
        try:
            linearize(p, th)
        except ModelError:
            continue
        held.append(th)
    if not held:
        raise ModelError("no opening inside the travel can be held by a current within 0 .. i_max")
    return [float(x) for x in np.linspace(held[0], held[-1], count)] if count > 1 else [held[-1]]


def schedule(
    p: ServoParams,
    setpoints: Sequence[float] | None = None,
    spec: Spec | None = None,
    *,
    form: Form = "pd",
    scenario: Scenario | Mapping[str, Any] | None = None,
) -> list[dict[str, Any]]:
    """A gain schedule: one row ``{"setpoint", "kp", "ki", "kd", "meets_spec", "settling_time"}``
    per setpoint (default :func:`reachable_setpoints`); gains null with the reason where none
    settles."""
    rows = []
    for th in setpoints if setpoints is not None else reachable_setpoints(p):
        try:
            t = tune(p, th, spec, form=form, scenario=scenario)
        except ModelError as exc:
            rows.append({"setpoint": th, "kp": None, "ki": None, "kd": None, "meets_spec": False,
                         "settling_time": None, "reason": str(exc)})  # fmt: skip
            continue
        g = t["gains"] or {"kp": None, "ki": None, "kd": None}
        ver = t["verification"]
        rows.append(
            {
                "setpoint": th,
                **g,
                "meets_spec": t["meets_spec"],
                "settling_time": ver["metrics"]["settling_time_2pct"] if ver else None,
                "reason": t["reason"],
            }
        )
    return rows
