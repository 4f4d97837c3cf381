"""Sobol indices of a Monte Carlo study (model/sensitivity.py)."""

import numpy as np
import pytest

from model import Scenario, ServoParams
from model.sensitivity import indices, problem, runs, saltelli_cases
from model.sweeps import run_study

TOL = {
    "p1": {"dist": "uniform", "half_width": "10 kPa"},
    "T2": {"dist": "uniform", "half_width": "10 K"},
    "d1": {"dist": "uniform", "half_width": "0.05 mm"},
}


def rows_of(cases, y):
    return [
        {**c, "ok": True, "p2.settling_time_2pct": v, "theta.final_value": v}
        for c, v in zip(cases, y, strict=True)
    ]


def test_saltelli_needs_n_2d_plus_2_runs():
    base = ServoParams()
    cases = saltelli_cases(base, TOL, 16)
    assert len(cases) == runs(16, 3) == 16 * 8
    lo, hi = np.array(problem(base, TOL)["bounds"]).T
    x = np.array([[c[n] for n in TOL] for c in cases])
    assert np.all(x >= lo) and np.all(x <= hi)


def test_indices_of_a_linear_function_are_its_variance_shares():
    # Y = u1 + 2 u2 with u uniform on [-1, 1]: S1 = ST = 1/5, 4/5, 0 (variances a_i^2 / 3)
    base = ServoParams()
    cases = saltelli_cases(base, TOL, 1024)
    b = problem(base, TOL)["bounds"]
    u = {
        n: (np.array([c[n] for c in cases]) - (lo + hi) / 2) / ((hi - lo) / 2)
        for n, (lo, hi) in zip(TOL, b, strict=True)
    }
    out = indices(base, TOL, rows_of(cases, u["p1"] + 2 * u["T2"]), outputs=["response_time"])
    res = out["response_time"]
    for name, share in {"p1": 0.2, "T2": 0.8, "d1": 0.0}.items():
        assert res["S1"][name] == pytest.approx(share, abs=0.03)
        assert res["ST"][name] == pytest.approx(share, abs=0.03)
    assert res["ranking"] == ["T2", "p1", "d1"] and res["runs_excluded"] == 0 and "note" not in res


@pytest.mark.parametrize("seed", [0, 7])
def test_the_confidence_intervals_are_reproducible(seed):
    """The same rows and seed give the same intervals (their bootstrap is seeded, seed 0 too), and
    another seed other intervals."""
    base = ServoParams()
    cases = saltelli_cases(base, TOL, 64, seed=seed)
    y = np.array([c["p1"] + 3 * c["T2"] for c in cases])
    a, b, c = (
        indices(base, TOL, rows_of(cases, y), outputs=["response_time"], seed=s)["response_time"]
        for s in (seed, seed, seed + 1)
    )
    assert a["S1_conf"] == b["S1_conf"] and a["ST_conf"] == b["ST_conf"]
    assert a["S1_conf"] != c["S1_conf"]


def test_runs_without_a_response_time_are_counted_and_left_out():
    base = ServoParams()
    cases = saltelli_cases(base, TOL, 64)
    y = np.array([c["p1"] for c in cases])
    rows = rows_of(cases, y)
    for r in rows[:3] + rows[20:21]:  # four runs that did not settle, in two groups of 8
        r["p2.settling_time_2pct"] = None
    out = indices(base, TOL, rows)
    rt, fa = out["response_time"], out["final_angle"]
    assert rt["runs_undefined"] == 4 and rt["runs_excluded"] == 16 and rt["runs_used"] == 64 * 8 - 16
    assert "4 runs have no p2.settling_time_2pct" in rt["note"]
    assert fa["runs_excluded"] == 0 and fa["ranking"][0] == "p1"
    assert rt["ST"]["p1"] == pytest.approx(1.0, abs=0.05)


def test_on_the_model_every_run_has_a_final_angle():
    base = ServoParams()
    tol = {"p1": {"dist": "uniform", "half_width": "5 kPa"}, "Fc": {"dist": "uniform", "half_width": "1 N"}}
    cases = saltelli_cases(base, tol, 8)
    rows = run_study(base, Scenario(t_end=1.5), cases)
    assert all(r["ok"] for r in rows)
    out = indices(base, tol, rows, seed=1)
    assert out["runs"] == 8 * 6 and out["base_samples"] == 8
    fa = out["final_angle"]
    assert fa["runs_excluded"] == 0 and sorted(fa["ranking"]) == ["Fc", "p1"]
    assert all(np.isfinite(fa[k][n]) for k in ("S1", "ST", "ST_conf") for n in tol)


def test_bad_tolerances():
    with pytest.raises(ValueError, match="tolerance above zero"):
        problem(ServoParams(), {"p1": {"dist": "uniform", "half_width": 0}})
    with pytest.raises(ValueError, match="not a parameter"):
        problem(ServoParams(), {"nope": {"half_width": 1}})
