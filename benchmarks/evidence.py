"""Save, then compare, the outputs of a fixed set of cases: the evidence that a refactor preserves
behaviour.

Every scenario kind on both presets (and the scipy path for three of them), every static curve,
two linearisations, the paper's three sweeps and a small Monte Carlo. Before a structural change::

    python -m benchmarks.evidence save before.json

and after it::

    python -m benchmarks.evidence compare before.json     # prints the largest relative difference

A change that should preserve behaviour shows none above 1e-12. A change of what the model computes
(a new preset value, a physics fix) shows where and by how much.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from collections.abc import Iterator
from typing import Any

import numpy as np

from model import Scenario, ServoParams, simulate
from model.linearize import linearize
from model.static import static_curve
from model.sweeps import PAPER_STUDIES, grid_cases, monte_carlo_cases, run_study

KINDS: dict[str, dict[str, Any]] = {
    "ff80": {"kind": "feedforward_step", "target": "80 deg", "t_end": 3.0},
    "ff45_eq": {
        "kind": "feedforward_step",
        "target": "45 deg",
        "t_end": 2.0,
        "start": "equilibrium",
        "initial_current": "10 mA",
        "t_step": 0.2,
    },
    "angle80": {"kind": "angle_step", "target": "80 deg", "t_end": 3.0},
    "angle60_pid": {"kind": "angle_step", "target": "60 deg", "t_end": 2.0, "controller": {"ki": 0.01}},
    "current50": {"kind": "current_step", "current": "50 mA", "t_end": 2.0},
    "prof_cur_ramp": {
        "kind": "profile",
        "t_end": 2.0,
        "profile": {"of": "current", "shape": "ramp", "start": "0 mA", "end": "80 mA", "t0": 0.2},
    },
    "prof_sp_sine": {
        "kind": "profile",
        "t_end": 2.0,
        "profile": {"of": "setpoint", "shape": "sine", "offset": "65 deg", "amplitude": "10 deg"},
    },
    "prof_sp_table": {
        "kind": "profile",
        "t_end": 2.0,
        "profile": {
            "of": "setpoint",
            "shape": "table",
            "times": [0, 0.5, 1.0, 2.0],
            "values": ["50 deg", "60 deg", "75 deg", "75 deg"],
        },
    },
}
SCIPY_TOO = ("ff80", "angle80", "prof_cur_ramp")
TOLERANCES = {"p1": {"dist": "uniform", "half_width": "10 kPa"}, "T2": {"dist": "normal", "sigma": "5 K"}}


def _plain(o: Any) -> Any:
    """JSON-ready: arrays and tuples as lists of floats, numpy scalars as floats."""
    return json.loads(json.dumps(o, default=lambda x: np.asarray(x, dtype=float).tolist()))


def simulations() -> dict[str, Any]:
    out: dict[str, Any] = {}
    for preset in ("paper", "physical"):
        p = ServoParams.preset(preset)
        for name, sc in KINDS.items():
            for method in ("Rodas4", "LSODA") if name in SCIPY_TOO else ("Rodas4",):
                key = f"{preset}/{name}/{method}"
                try:
                    r = simulate(p, Scenario(**sc, solver={"method": method}))
                except Exception as exc:  # a refusal is an output too
                    out[key] = {"error": str(exc)}
                    continue
                metrics = {k: dataclasses.asdict(m) for k, m in r.metrics.items()}
                out[key] = {"t": r.t, **r.series, "metrics": metrics, "events": r.events}
    return out


def statics() -> dict[str, Any]:
    out: dict[str, Any] = {}
    for preset in ("paper", "physical"):
        p = ServoParams.preset(preset)
        for c in ("torque_motor", "flapper", "actuator", "chain", "n_family"):
            curve = static_curve(c, p)
            out[f"{preset}/{c}"] = {"columns": curve.columns, "notes": curve.notes}
        for th in (45.0, 70.0):
            out[f"{preset}/linearize{th:g}"] = dataclasses.asdict(linearize(p, math.radians(th)))
    return out


def studies() -> dict[str, Any]:
    base = ServoParams()
    sc = Scenario(kind="feedforward_step", target="80 deg", t_end=6.0)
    out: dict[str, Any] = {}
    for name, st in PAPER_STUDIES.items():
        out[f"sweep/{name}"] = run_study(base, sc, grid_cases({name: list(st["values"])}), hold=st["hold"])
    cases = monte_carlo_cases(base, TOLERANCES, 20, seed=1)
    out["monte_carlo"] = run_study(base, Scenario(kind="angle_step", t_end=2.0), cases)
    return out


def flatten(o: Any, pre: str = "") -> Iterator[tuple[str, Any]]:
    if isinstance(o, dict):
        for k, v in o.items():
            yield from flatten(v, f"{pre}/{k}")
    elif isinstance(o, list):
        for i, v in enumerate(o):
            yield from flatten(v, f"{pre}[{i}]")
    else:
        yield pre, o


def _difference(v: Any, w: Any) -> float | None:
    """The relative difference of two floats (0 for equal or both NaN), None for unequal others."""
    if isinstance(v, float) and isinstance(w, float):
        if v == w or (math.isnan(v) and math.isnan(w)):
            return 0.0
        return abs(v - w) / max(abs(v), abs(w), 1e-300)
    return 0.0 if v == w else None


def compare(ref: dict[str, Any], new: dict[str, Any]) -> int:
    a, b = dict(flatten(ref)), dict(flatten(new))
    missing, extra = sorted(set(a) - set(b)), sorted(set(b) - set(a))
    worst, bad = 0.0, []
    for k in a.keys() & b.keys():
        d = _difference(a[k], b[k])
        if d is not None:
            worst = max(worst, d)
        if d is None or d > 1e-12:
            bad.append((k, a[k], b[k], d))
    print(f"compared {len(a)} values: {len(missing)} missing, {len(extra)} new")
    print(f"largest relative difference {worst:.3g}; values over 1e-12: {len(bad)}")
    for row in sorted(bad)[:20]:
        print("  ", *row)
    for k in missing[:10]:
        print("   missing", k)
    return 1 if bad or missing else 0


def main(argv: list[str]) -> int:
    if len(argv) != 2 or argv[0] not in ("save", "compare"):
        print("usage: python -m benchmarks.evidence save|compare FILE", file=sys.stderr)
        return 2
    data = _plain({"simulate": simulations(), "static": statics(), "studies": studies()})
    if argv[0] == "save":
        with open(argv[1], "w") as fh:
            json.dump(data, fh)
        print(f"saved {sum(1 for _ in flatten(data))} values to {argv[1]}")
        return 0
    with open(argv[1]) as fh:
        return compare(json.load(fh), data)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
