"""POST /api/simulate?format=f32: the compact binary body the page's what-if reads."""

from __future__ import annotations

import numpy as np

from server.serialize import F32_MEDIA_TYPE, f32_decode

BODY = {
    "params": {"d1": "0.8 mm"},
    "scenario": {"kind": "angle_step", "target": "60 deg", "t_end": 1.0},
    "output": {"n_points": 201, "series": ["p2", "theta", "setpoint"]},
}


def test_f32_equals_the_json_series(compiled, client):
    js = client.post("/api/simulate", json=BODY).json()
    r = client.post("/api/simulate?format=f32", json=BODY)
    assert r.status_code == 200
    assert r.headers["content-type"].startswith(F32_MEDIA_TYPE)
    head, cols = f32_decode(r.content)
    assert head["series"] == ["t", "p2", "theta", "setpoint"]
    assert head["n"] == 201
    assert head["units"]["p2"] == "Pa" and head["display_units"]["theta"] == "deg"
    assert head["model_version"] == js["model_version"] and head["format_version"] == js["format_version"]
    assert head["metrics"] == js["metrics"] and head["params"] == js["params"]
    assert isinstance(head["run"], str)
    for k in head["series"]:
        np.testing.assert_allclose(cols[k], np.asarray(js["series"][k], dtype=float), rtol=1e-6)
    # only the series asked for, four bytes a sample: far below the JSON's body
    assert len(r.content) < 4 * 201 * 4 + 4096
    assert len(r.content) < len(client.post("/api/simulate", json=BODY).content) / 2


def test_f32_bad_series_is_422(client):
    bad = {**BODY, "output": {"series": ["p2", "nope"]}}
    r = client.post("/api/simulate?format=f32", json=bad)
    assert r.status_code == 422
    assert "nope" in r.text
