"""The command line, run as a user would."""

import json
import subprocess
import sys

import pytest
from scipy.io import loadmat


def cli(*args, check=True):
    return subprocess.run(
        [sys.executable, "-m", "server.cli", *args], capture_output=True, text=True, check=check
    )


def test_simulate_baseline_json():
    out = cli(
        "simulate", "--scenario", "feedforward_step", "--target", "80deg", "--t-end", "3", "--format", "json"
    )
    d = json.loads(out.stdout)
    assert set(d) >= {"params", "scenario", "units", "series", "metrics"}
    assert d["metrics"]["p2"]["settling_time_2pct"] == pytest.approx(0.632, rel=0.05)
    assert d["units"]["p2"] == "Pa" and len(d["series"]["t"]) == 601


def test_simulate_angle_step_holds_80():
    d = json.loads(cli("simulate", "--scenario", "angle_step", "--target", "80deg").stdout)
    assert d["metrics"]["theta"]["final_value"] == pytest.approx(1.3963, abs=2e-3)


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--set", "d1=-1mm"], ["d1", "-1 mm", "allowed range", "mm"]),
        (["--set", "V=abc"], ["V", "abc", "allowed range", "mL"]),
        (["--set", "bogus=1"], ["bogus", "not a parameter"]),
        (["--target", "30deg"], ["target", "cannot be held"]),
        (["--t-end", "-1"], ["t_end", "allowed range"]),
    ],
)
def test_bad_input_one_clear_line(args, words):
    out = cli("simulate", *args, check=False)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    for w in words:
        assert w in lines[0], lines[0]
    assert out.stdout == ""


def test_csv_and_mat(tmp_path):
    out = cli("simulate", "--set", "d1=0.75mm", "--format", "csv", "--n-points", "11")
    lines = [line for line in out.stdout.strip().splitlines() if not line.startswith("#")]
    assert lines[0].startswith("t [s],p2 [Pa]") and len(lines) == 12
    f = tmp_path / "run.mat"
    cli("simulate", "--format", "mat", "-o", str(f))
    m = loadmat(f)
    assert m["p2"].size == 601 and "metrics" in m


def test_static_and_sweep():
    d = json.loads(cli("static", "n_family").stdout)
    assert "p2_n0.32" in d["columns"]
    out = cli("sweep", "--vary", "d1=0.5mm,1mm", "--hold", "n", "--workers", "1").stdout
    rows = [line for line in out.strip().splitlines() if not line.startswith("#")]
    assert len(rows) == 3 and "p2.settling_time_2pct" in rows[0]
    grid = cli(
        "sweep", "--vary", "V=25mL,50mL", "--vary", "T2=130degC,180degC", "--workers", "2", "--format", "json"
    ).stdout
    assert len(json.loads(grid)["rows"]) == 4
