"""`apu-servo tune` and `apu-servo map` run as a user would, and the `--vary START:STOP:COUNT` form."""

import csv
import io
import json
import subprocess
import sys

import pytest

from server.cli import main, vary_values


def cli(*args):
    return subprocess.run([sys.executable, "-m", "server.cli", *args], capture_output=True, text=True)


def test_vary_accepts_lists_and_start_stop_count():
    v = vary_values(["V=25mL:125mL:5", "d1=0.5mm,1mm", "controller.kp=1mA/deg:3mA/deg:3"])
    assert v["V"] == pytest.approx([25e-6, 50e-6, 75e-6, 100e-6, 125e-6])
    assert v["d1"] == ["0.5mm", "1mm"]
    assert v["controller.kp"][1] == pytest.approx(2e-3 / (3.141592653589793 / 180))


@pytest.mark.parametrize(
    ("flag", "words"),
    [
        ("V=25mL:125mL", "START:STOP:COUNT"),
        ("V=25mL:125mL:0", "COUNT = '0'"),
        ("Vx=1:2:3", "Vx"),
        ("V=25kg:125mL:3", "V"),
    ],
)
def test_bad_vary_is_one_line_naming_it(flag, words, capsys):
    assert main(["map", "--vary", flag]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and words in err


def test_tune_prints_gains_that_settle_the_v125_case():
    base = ["--set", "V=125mL", "--set", "load_model=angle_dependent"]
    out = cli("tune", *base, "--target", "80deg")
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    g = d["gains"]
    assert set(g) == {"kp", "ki", "kd"} and d["meets_spec"] and d["margins"]["stable"]
    assert d["verification"]["metrics"]["settled"]
    run = cli(
        "simulate", *base, "--scenario", "angle_step", "--target", "80deg",
        "--kp", str(g["kp"]), "--ki", str(g["ki"]), "--kd", str(g["kd"]),
    )  # fmt: skip
    theta = json.loads(run.stdout)["metrics"]["theta"]
    assert theta["settled"] and theta["reason"] is None


def test_tune_refuses_a_bad_spec():
    out = cli("tune", "--spec", "overshoot=150%")
    assert out.returncode == 2 and "spec.overshoot" in out.stderr and "0 .. 100 %" in out.stderr


def test_map_writes_one_classified_row_per_case():
    out = cli(
        "map", "--vary", "V=50mL:125mL:2", "--vary", "d1=0.5mm,1mm", "--hold", "n", "--workers", "1",
        "--format", "csv",
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    lines = [x for x in out.stdout.splitlines() if not x.startswith("#")]
    rows = list(csv.DictReader(io.StringIO("\n".join(lines))))
    assert len(rows) == 4
    by = {(round(float(r["V [m^3]"]) * 1e6), round(float(r["d1 [m]"]) * 1e4)): r for r in rows}  # mL, 0.1 mm
    assert by[(50, 10)]["class"] == "settles" and float(by[(50, 10)]["settling_time"]) > 0
    assert by[(50, 5)]["class"] == "limit_cycle" and float(by[(50, 5)]["amplitude"]) > 0
    j = json.loads(cli("map", "--vary", "V=50mL,125mL", "--workers", "1", "--format", "json").stdout)
    assert [r["class"] for r in j["rows"]] == ["settles", "still_moving"]


def test_tune_writes_a_schedule_that_simulate_runs(tmp_path):
    """`tune --schedule N --controller-out FILE`, then `simulate --controller FILE`: the V = 125 mL
    case settles at a setpoint between the schedule's rows, where the default gains keep moving."""
    base = ["--set", "V=125mL", "--set", "load_model=angle_dependent"]
    ctl = tmp_path / "controller.json"
    out = cli("tune", *base, "--schedule", "2", "--controller-out", str(ctl))
    assert out.returncode == 0, out.stderr
    rows = json.loads(ctl.read_text())["schedule"]
    assert [r["setpoint"] for r in rows] == [r["setpoint"] for r in json.loads(out.stdout)["schedule"]]
    assert all(set(r) == {"setpoint", "kp", "ki", "kd"} for r in rows)
    for target in ("80deg", "89deg"):
        run = cli("simulate", *base, "--scenario", "angle_step", "--target", target, "--controller", str(ctl))
        assert run.returncode == 0, run.stderr
        body = json.loads(run.stdout)
        assert body["metrics"]["theta"]["settled"], target
        assert body["scenario"]["controller"]["schedule"] == rows


def test_a_bad_controller_file_is_one_line_naming_it(tmp_path, capsys):
    bad = tmp_path / "c.json"
    bad.write_text(json.dumps({"schedule": [{"setpoint": "50deg", "kp": 1}, {"setpoint": "40deg", "kp": 1}]}))
    assert main(["simulate", "--scenario", "angle_step", "--controller", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "schedule[1].setpoint = 40 deg" in err
    assert main(["simulate", "--controller", str(tmp_path / "none.json")]) == 2
    assert "--controller" in capsys.readouterr().err
    assert main(["tune", "--controller-out", str(tmp_path / "x.json")]) == 2
    assert "--schedule" in capsys.readouterr().err
