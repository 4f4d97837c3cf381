"""The CLI's --fault option: repeatable, the same faults as the API, one clear line for a bad one."""

import json
import subprocess
import sys

import pytest


def cli(*args, check=True):
    return subprocess.run(
        [sys.executable, "-m", "server.cli", *args], capture_output=True, text=True, check=check
    )


def test_faults_reach_the_scenario_and_act():
    args = ("simulate", "--scenario", "current_step", "--current", "12mA", "--t-end", "3")
    healthy = json.loads(cli(*args).stdout)
    out = json.loads(cli(*args, "--fault", "chamber_leak=0.3mm@1s", "--fault", "sensor_bias=2deg@2").stdout)
    assert [f["kind"] for f in out["scenario"]["faults"]] == ["chamber_leak", "sensor_bias"]
    assert out["scenario"]["faults"][0]["at"] == 1.0
    assert out["series"]["p2"][-1] < healthy["series"]["p2"][-1] - 1e3  # the leak lowers p2


@pytest.mark.parametrize(
    ("fault", "words"),
    [
        ("valve_gone=1@1", ["valve_gone", "allowed", "chamber_leak"]),
        ("spring_weak=2@1", ["spring_weak", "remaining fraction", "0 .. 1"]),
        ("supply_drop=-200kPa@1", ["supply_drop", "p1", "outside the allowed range"]),
    ],
)
def test_a_bad_fault_is_one_clear_line(fault, words):
    out = cli("simulate", "--fault", fault, check=False)
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    for w in words:
        assert w in lines[0], lines[0]
