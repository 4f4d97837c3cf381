"""The FMU (`apu-servo fmu`): built, simulated with fmpy and compared with simulate()."""

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from model import Scenario, ServoParams, simulate
from model.cosim import CoSimulation
from model.inputs import Change

fmpy = pytest.importorskip("fmpy")

P1_STEP = 170e3  # Pa, the supply pressure from 0.5 s on
CURRENT = 0.03  # A


def reference(params, t):
    sc = Scenario(
        kind="current_step", current=CURRENT, t_end=1.0, changes=[Change(param="p1", at=0.5, to=P1_STEP)]
    )
    return simulate(params, sc, t_eval=t)


def inputs(p1):
    return np.array(
        [(0.0, CURRENT, p1), (0.5, CURRENT, p1), (0.5, CURRENT, P1_STEP), (1.0, CURRENT, P1_STEP)],
        dtype=[("time", float), ("current", float), ("p1", float)],
    )


@pytest.fixture(scope="module")
def fmu(tmp_path_factory):
    path = tmp_path_factory.mktemp("fmu") / "apu_servo.fmu"
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "server.cli",
            "fmu",
            "-o",
            str(path),
            "--set",
            "d1=0.9mm",
            "--current",
            "30mA",
        ],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr
    return path


def test_cosimulation_follows_simulate_with_the_same_changes():
    p = ServoParams()
    cs = CoSimulation(p, current=CURRENT)
    t, rows = [0.0], [cs.outputs()]
    for _ in range(100):
        if abs(cs.t - 0.5) < 1e-9:
            cs.set_inputs(p1=P1_STEP)
        cs.step(0.01)
        t.append(cs.t)
        rows.append(cs.outputs())
    r = reference(p, np.array(t))
    for s in ("p2", "y", "theta", "F"):
        got = np.array([row[s] for row in rows])
        assert np.max(np.abs(got - r[s])) < 1e-3 * np.ptp(r[s]), s  # 0.1 % of the range


def test_fmu_describes_its_variables(fmu):
    md = fmpy.read_model_description(str(fmu))
    by = {v.name: v for v in md.modelVariables}
    assert md.fmiVersion == "2.0" and md.coSimulation is not None
    assert {n for n, v in by.items() if v.causality == "input"} == {"current", "p1"}
    assert {"p2", "y", "theta", "F"} <= {n for n, v in by.items() if v.causality == "output"}
    assert float(by["d1"].start) == pytest.approx(0.9e-3) and by["d1"].causality == "parameter"
    assert float(by["current"].start) == pytest.approx(CURRENT)
    with zipfile.ZipFile(fmu) as z:
        assert "binaries/linux64/ApuServo.so" in z.namelist()


def test_fmu_round_trip_with_fmpy_matches_simulate(fmu):
    p = ServoParams(d1=0.9e-3)
    res = fmpy.simulate_fmu(
        str(fmu),
        stop_time=1.0,
        step_size=0.01,
        output_interval=0.01,
        input=inputs(p.p1),
        output=["p2", "y", "theta", "F"],
    )
    r = reference(p, np.asarray(res["time"]))
    for s in ("p2", "y", "theta", "F"):
        assert np.max(np.abs(res[s] - r[s])) < 1e-3 * np.ptp(r[s]), s  # 0.1 % of the range


def test_fmu_needs_an_fmu_name(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "server.cli", "fmu", "-o", str(tmp_path / "x.zip")],
        capture_output=True,
        text=True,
    )
    assert out.returncode == 2 and "ends in .fmu" in out.stderr


@pytest.mark.skipif(not os.environ.get("APU_SERVO_FMU_VENV"), reason="slow: set APU_SERVO_FMU_VENV=1 to run")
def test_fmu_runs_from_another_venv(fmu, tmp_path):
    """A fresh venv (no system site packages) with the project and fmpy installed runs the FMU."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
    py = venv / "bin" / "python"
    root = Path(__file__).resolve().parent.parent
    subprocess.run([str(py), "-m", "pip", "install", "-q", str(root), "fmpy>=0.3"], check=True)
    script = (
        "import fmpy, sys; r = fmpy.simulate_fmu(sys.argv[1], stop_time=1.0, step_size=0.01, "
        "output=['theta']); print(r['theta'][-1])"
    )
    out = subprocess.run([str(py), "-c", script, str(fmu)], capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    p = ServoParams(d1=0.9e-3)
    r = simulate(p, Scenario(kind="current_step", current=CURRENT, t_end=1.0))
    assert float(out.stdout.split()[-1]) == pytest.approx(r["theta"][-1], rel=1e-4)
