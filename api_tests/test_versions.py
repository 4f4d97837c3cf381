"""Every export carries the format version and the model version (JSON, CSV, MAT, job results)."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import time
from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient
from scipy.io import loadmat

from model import MODEL_VERSION
from server.app import create_app
from server.serialize import FORMAT_VERSION, csv_comment, rows_csv, series_csv

from .conftest import make_settings

VERSIONS = {"format_version": FORMAT_VERSION, "model_version": MODEL_VERSION}
COMMENT = f"# apu-servo format_version={FORMAT_VERSION} model_version={MODEL_VERSION}"
REQ = {"scenario": {"t_end": 0.5}, "output": {"n_points": 11, "series": ["p2"]}}


@pytest.fixture(scope="module")
def vc(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TestClient]:
    with TestClient(create_app(make_settings(tmp_path_factory.mktemp("versions")))) as c:
        yield c


def test_the_comment_line_is_the_first_of_every_csv() -> None:
    assert csv_comment() == COMMENT + "\n"
    assert series_csv({"t": [0.0, 1.0]}, {"t": "s"}).splitlines() == [COMMENT, "t [s]", "0.0", "1.0"]
    assert rows_csv([{"case": 0}]).splitlines() == [COMMENT, "case", "0"]


def test_simulate_json_csv_and_mat(vc: TestClient) -> None:
    body = vc.post("/api/simulate", json=REQ).json()
    assert {k: body[k] for k in VERSIONS} == VERSIONS
    lines = vc.post("/api/simulate", params={"format": "csv"}, json=REQ).text.splitlines()
    assert lines[0] == COMMENT and lines[1] == "t [s],p2 [Pa]" and len(lines) == 13
    m = loadmat(io.BytesIO(vc.post("/api/simulate", params={"format": "mat"}, json=REQ).content))
    assert int(m["format_version"].item()) == FORMAT_VERSION
    assert int(m["model_version"].item()) == MODEL_VERSION


def test_static_json_and_csv(vc: TestClient) -> None:
    body = vc.post("/api/static/flapper", json={"n_points": 5}).json()
    assert {k: body[k] for k in VERSIONS} == VERSIONS
    text = vc.post("/api/static/flapper", params={"format": "csv"}, json={"n_points": 5}).text
    assert text.splitlines()[0] == COMMENT


def test_job_results_json_and_csv(vc: TestClient) -> None:
    r = vc.post("/api/jobs", json={"kind": "cases", "cases": [{"d1": "0.75 mm"}], "scenario": {"t_end": 0.5}})
    assert r.status_code == 202, r.text
    job = r.json()["id"]
    for _ in range(600):
        if vc.get(f"/api/jobs/{job}").json()["state"] in ("done", "failed"):
            break
        time.sleep(0.05)
    body = vc.get(f"/api/jobs/{job}/results").json()
    assert {k: body[k] for k in VERSIONS} == VERSIONS and len(body["rows"]) == 1
    lines = vc.get(f"/api/jobs/{job}/results", params={"format": "csv"}).text.splitlines()
    assert lines[0] == COMMENT and "case" in lines[1].split(",") and len(lines) == 3


def test_cli_json_carries_the_versions() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "server.cli", "simulate", "--t-end", "0.5", "--n-points", "5"],
        capture_output=True,
        text=True,
        check=True,
    )
    d = json.loads(out.stdout)
    assert {k: d[k] for k in VERSIONS} == VERSIONS and len(d["series"]["t"]) == 5
