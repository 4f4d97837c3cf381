"""The paper's equations as printed, from the command line: Eq. 3 uncapped, the load held."""

import json
import math
import subprocess
import sys

import pytest


def cli(*args):
    return subprocess.run([sys.executable, "-m", "server.cli", *args], capture_output=True, text=True)


def test_small_nozzle_case_runs_with_the_curtain_law():
    out = cli("simulate", "--set", "d1=0.25mm", "--set", "d2=0.175mm", "--t-end", "25", "--format", "json")
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert d["metrics"]["p2"]["settling_time_2pct"] > 5.0  # 1/d1^2: far slower than the baseline


def test_small_nozzle_case_refused_with_the_bore_limit():
    out = cli(
        "simulate", "--set", "d1=0.25mm", "--set", "d2=0.175mm", "--t-end", "25",
        "--set", "nozzle_area=bore_limited",
    )  # fmt: skip
    assert out.returncode == 2
    assert "cannot be held" in out.stderr and "kPa gauge" in out.stderr


def test_held_load_open_loop_step_ends_near_80_deg():
    out = cli("simulate", "--set", "load_model=held_at_target", "--t-end", "6", "--format", "json")
    assert out.returncode == 0, out.stderr
    theta = json.loads(out.stdout)["metrics"]["theta"]["final_value"]
    assert math.degrees(theta) == pytest.approx(80.0, abs=1.5)


def test_baseline_unchanged():
    d = json.loads(cli("simulate", "--t-end", "3", "--format", "json").stdout)
    assert d["metrics"]["p2"]["settling_time_2pct"] == pytest.approx(0.6315, abs=0.0006)
    assert math.degrees(d["metrics"]["theta"]["final_value"]) == pytest.approx(58.4, abs=0.05)
