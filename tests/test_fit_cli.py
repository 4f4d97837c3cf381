"""`apu-servo fit`, run as a user would."""

import json
import subprocess
import sys

import numpy as np
import pytest

from model import Scenario, ServoParams, simulate
from server.serialize import series_csv


def cli(*args):
    return subprocess.run([sys.executable, "-m", "server.cli", *args], capture_output=True, text=True)


def test_fit_recovers_synthetic_parameters(tmp_path):
    r = simulate(ServoParams(C1=0.5, Fc=10.0, By=5.0), Scenario(), n_points=201)
    rng = np.random.default_rng(0)
    cols = {
        "t": r.t,
        **{s: r[s] + rng.normal(0, 0.01 * np.ptp(r[s]), r.t.size) for s in ("p2", "y", "theta")},
    }
    path = tmp_path / "step.csv"
    path.write_text(series_csv(cols, {k: r.units[k] for k in cols}))
    out = cli("fit", str(path), "--free", "C1,Fc,By", "--scenario", "feedforward_step", "--target", "80deg")
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert d["format_version"] >= 1 and d["identifiable"] is True
    for name, true in {"C1": 0.5, "Fc": 10.0, "By": 5.0}.items():
        e = d["estimates"][name]
        assert e["ci_low"] <= true <= e["ci_high"], (name, e)
    assert d["rms_pct"] == pytest.approx(1.0, rel=0.2)


@pytest.mark.parametrize(
    ("text", "free", "says"),
    [
        ("t [s],p2 [Pa]\n0,1\n1,2\n0.5,3\n2,4\n3,5\n", "C1", "row 4, column 't'"),
        (
            "current [A],p2 [Pa]\n0,1\n0.01,2\n0.02,3\n0.03,4\n0.04,5\n",
            "C2",
            "'C2' is not a numeric parameter",
        ),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, text, free, says):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    out = cli("fit", str(path), "--free", free)
    assert out.returncode == 2
    assert says in out.stderr and out.stderr.count("\n") == 1


def test_sweep_monte_carlo_sensitivity_states_runs_and_gives_indices():
    out = cli(
        *("sweep", "--monte-carlo", "4", "--tol", "p1=5kPa", "--tol", "Fc=normal:0.5N"),
        *("--sensitivity", "final_angle,response_time", "--t-end", "1", "--format", "json", "--workers", "1"),
    )
    assert out.returncode == 0, out.stderr
    assert "N(2D+2) = 4*(2*2+2) = 24 runs" in out.stderr
    d = json.loads(out.stdout)
    assert len(d["rows"]) == 24 and d["sensitivity"]["parameters"] == ["p1", "Fc"]
    assert sorted(d["sensitivity"]["final_angle"]["ranking"]) == ["Fc", "p1"]


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (("--monte-carlo", "4"), "needs at least one --tol"),
        (("--monte-carlo", "4", "--tol", "p1=beta:5kPa"), "uniform (default) or normal"),
        (("--monte-carlo", "4", "--tol", "p1=5kPa", "--sensitivity", "speed"), "--sensitivity speed"),
        (("--vary", "d1=1mm", "--sensitivity"), "goes with --monte-carlo"),
        (
            ("--monte-carlo", "4", "--tol", "p1=5kPa", "--sensitivity", "--format", "csv"),
            "no room for the indices",
        ),
    ],
)
def test_sweep_monte_carlo_bad_options(args, says):
    out = cli("sweep", *args)
    assert out.returncode == 2 and says in out.stderr, out.stderr
