"""`apu-servo params`: every parameter from its one home, as a text table or one JSON object."""

import json
import subprocess
import sys

import pytest

from model.params import PRESETS, ServoParams, parameter_table


def cli(*args, check=True):
    return subprocess.run(
        [sys.executable, "-m", "server.cli", *args], capture_output=True, text=True, check=check
    )


@pytest.fixture(scope="module")
def listing():
    return json.loads(cli("params", "--format", "json").stdout)


def test_json_lists_every_parameter_with_units_range_and_presets(listing):
    rows = {r["name"]: r for r in listing["parameters"]}
    assert list(rows) == list(ServoParams.model_fields)
    assert set(listing["presets"]) == set(PRESETS)
    d1 = rows["d1"]
    assert (d1["unit"], d1["display_unit"], d1["range"]) == ("m", "mm", "0.05 .. 5 mm")
    assert d1["minimum"] == pytest.approx(0.05e-3) and d1["maximum"] == pytest.approx(5e-3)
    assert d1["presets"] == {"paper": pytest.approx(1e-3), "physical": pytest.approx(1e-3)}
    assert rows["b0"]["range"] == "-80 .. 80 deg"
    # a choice field (a Literal) gives its choices, and the presets differ where PRESETS says
    assert rows["chamber"]["choices"] == ["isothermal", "polytropic", "adiabatic"]
    assert rows["chamber"]["presets"] == {"paper": "isothermal", "physical": "polytropic"}
    assert rows["tau_tm"]["presets"]["physical"] == pytest.approx(0.005)
    assert rows["T0"]["presets"]["paper"] is None


def test_group_is_shown_when_the_metadata_has_one(listing):
    table = {r["name"]: r for r in parameter_table()}
    for r in listing["parameters"]:
        assert r.get("group") == table[r["name"]].get("group")


def test_text_is_an_aligned_table_in_display_units():
    lines = cli("params").stdout.splitlines()
    head = lines[0].split()
    assert head[:3] == ["name", "unit", "display"] and head[-2:] == list(PRESETS)
    assert len(lines) == 1 + len(ServoParams.model_fields)
    d1 = next(line for line in lines if line.startswith("d1 "))
    assert "0.05 .. 5 mm" in d1 and d1.split()[-2:] == ["1", "1"]  # 1 mm in both presets
    chamber = next(line for line in lines if line.startswith("chamber "))
    assert "isothermal | polytropic" in chamber and chamber.split()[-1] == "polytropic"
    # aligned: the presets' column starts at the same place on every row
    col = lines[0].index(next(iter(PRESETS)))
    assert all(line[col - 2 : col] == "  " for line in lines[1:])


def test_output_file(tmp_path):
    f = tmp_path / "params.json"
    cli("params", "--format", "json", "-o", str(f))
    assert json.loads(f.read_text())["parameters"][0]["name"] == "p1"


def test_every_parameter_is_listed_with_its_group():
    from model.params import GROUPS
    from server.cli import _table, params_listing

    listing = params_listing()
    rows = {r["name"]: r for r in listing["parameters"]}
    assert all(r["group"] in GROUPS for r in rows.values())
    lines = _table(listing).splitlines()
    assert lines[0].split()[4] == "group"
    d1 = next(line for line in lines if line.startswith("d1 "))
    assert rows["d1"]["group"].split()[0] in d1
