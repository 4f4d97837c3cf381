"""GET /api/fmu: the FMU download, with the CLI's options, and its errors."""

from __future__ import annotations

import io
import zipfile
from xml.etree import ElementTree

import pytest
from fastapi.testclient import TestClient


def test_fmu_download(client: TestClient) -> None:
    r = client.get("/api/fmu", params={"preset": "paper", "set": ["d1=0.9mm", "By=3"], "current": "30 mA"})
    assert r.status_code == 200, r.text
    assert 'filename="apu_servo.fmu"' in r.headers["content-disposition"]
    with zipfile.ZipFile(io.BytesIO(r.content)) as z:
        md = z.read("modelDescription.xml").decode()
    root = ElementTree.fromstring(md)
    assert root.get("fmiVersion") == "2.0"
    start = {v.get("name"): float(v[0].get("start", "nan")) for v in root.iter("ScalarVariable")}
    assert (
        start["d1"] == pytest.approx(0.9e-3)
        and start["By"] == 3.0
        and start["current"] == pytest.approx(0.03)
    )


def test_fmu_bad_options_are_422(client: TestClient) -> None:
    r = client.get("/api/fmu", params={"set": "nope=1"})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", "set", 0]
    r = client.get("/api/fmu", params={"set": "d1=99mm"})
    assert r.status_code == 422
    item = r.json()["detail"][0]
    assert "d1" in item["msg"] and "mm" in item["msg"], item
    r = client.get("/api/fmu", params={"current": "3 kPa"})
    assert r.status_code == 422 and "current" in str(r.json()["detail"][0]["loc"])
