"""REST routes over real HTTP (uvicorn on a loopback port): success, 404, 422 and limits."""

from __future__ import annotations

import io
import json
import math

import httpx
import pytest
from fastapi.testclient import TestClient
from scipy.io import loadmat

from server.app import create_app

from .conftest import ThreadServer, make_settings

BASELINE = {
    "params": {"d1": "0.75 mm"},
    "scenario": {"kind": "feedforward_step", "target": "80 deg", "t_end": 1.0},
    "output": {"n_points": 201},
}


@pytest.fixture(scope="module")
def http(tmp_path_factory: pytest.TempPathFactory):
    settings = make_settings(
        tmp_path_factory.mktemp("rest"), max_t_end=10.0, max_samples=5000, max_body_bytes=20_000
    )
    with ThreadServer(create_app(settings)) as srv, httpx.Client(base_url=srv.url, timeout=60) as c:
        yield c


def detail(r: httpx.Response) -> list[dict]:
    body = r.json()
    assert isinstance(body["detail"], list) and body["detail"]
    for item in body["detail"]:
        assert set(item) >= {"loc", "msg", "type", "input", "ctx"}
    return body["detail"]


def test_health(http: httpx.Client) -> None:
    r = http.get("/api/health")
    assert r.status_code == 200
    body = r.json()
    assert body["status"] == "ok" and "numpy" in body["versions"] and body["dask"] is False


def test_params_lists_units_bounds_and_presets(http: httpx.Client) -> None:
    body = http.get("/api/params").json()
    d1 = next(p for p in body["parameters"] if p["name"] == "d1")
    assert d1["unit"] == "m" and d1["display_unit"] == "mm"
    assert d1["minimum"] < d1["default"] < d1["maximum"] and d1["description"]
    assert set(body["presets"]) == {"paper", "physical"}
    assert body["presets"]["physical"]["values"]["chamber"] == "polytropic"
    assert body["series"]["p2"]["unit"] == "Pa"


def test_simulate_json(http: httpx.Client) -> None:
    r = http.post("/api/simulate", json=BASELINE)
    assert r.status_code == 200, r.text
    body = r.json()
    assert len(body["series"]["t"]) == 201 and body["units"]["p2"] == "Pa"
    assert body["params"]["d1"] == pytest.approx(0.75e-3)
    assert body["scenario"]["target"] == pytest.approx(math.radians(80))
    m = body["metrics"]["p2"]
    assert set(m) >= {"initial_value", "final_value", "settling_time_2pct", "rise_time", "overshoot_pct"}
    assert m["final_value"] > m["initial_value"]


def test_simulate_series_selection_csv_and_mat(http: httpx.Client) -> None:
    req = {**BASELINE, "output": {"n_points": 51, "series": ["p2", "theta"]}}
    body = http.post("/api/simulate", json=req).json()
    assert set(body["series"]) == {"t", "p2", "theta"}
    csv = http.post("/api/simulate", params={"format": "csv"}, json=req)
    assert csv.status_code == 200 and csv.headers["content-type"].startswith("text/csv")
    lines = [line for line in csv.text.strip().splitlines() if not line.startswith("#")]
    assert lines[0] == "t [s],p2 [Pa],theta [rad]" and len(lines) == 52
    assert float(lines[-1].split(",")[1]) == pytest.approx(body["series"]["p2"][-1])
    nd = http.post("/api/simulate", params={"format": "ndjson"}, json=req)
    assert nd.status_code == 200 and nd.headers["content-type"].startswith("application/x-ndjson")
    samples = [json.loads(line) for line in nd.text.splitlines()]
    assert len(samples) == 51 and samples[-1]["p2"] == body["series"]["p2"][-1]
    assert set(samples[0]) == {"t", "p2", "theta"}
    mat = http.post("/api/simulate", params={"format": "mat"}, json=req)
    assert mat.status_code == 200
    data = loadmat(io.BytesIO(mat.content))
    assert data["p2"].size == 51 and data["p2"].ravel()[-1] == pytest.approx(body["series"]["p2"][-1])


def test_simulate_dt_grid_and_closed_loop(http: httpx.Client) -> None:
    req = {"scenario": {"kind": "angle_step", "target": 1.0, "t_end": 0.5}, "output": {"dt": 0.01}}
    body = http.post("/api/simulate", json=req).json()
    assert len(body["series"]["t"]) == 51 and body["series"]["setpoint"][-1] == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("body", "loc", "words"),
    [
        ({"params": {"d1": "10 mm"}}, ["body", "params", "d1"], ["d1", "10 mm", "0.05 .. 5 mm"]),
        ({"params": {"d1": "abc"}}, ["body", "params", "d1"], ["d1", "abc", "allowed range"]),
        ({"params": {"V": -1}}, ["body", "params", "V"], ["V", "allowed range"]),
        ({"params": {"nope": 1}}, ["body", "params", "nope"], ["nope"]),
        ({"params": {"d1": [1]}}, ["body", "params", "d1"], ["d1"]),
        ({"scenario": {"kind": "jump"}}, ["body", "scenario", "kind"], ["kind", "jump"]),
        ({"scenario": {"target": "100 deg"}}, ["body", "scenario", "target"], ["target", "0 .. 90 deg"]),
        ({"scenario": {"controller": {"kp": -1}}}, ["body", "scenario", "controller", "kp"], ["kp", "range"]),
        ({"scenario": {"solver": {"method": "Euler"}}}, ["body", "scenario", "solver", "method"], ["method"]),
        ({"scenario": {"kind": "current_step"}}, ["body", "scenario"], ["current"]),
        ({"preset": "fast"}, ["body", "preset"], ["preset", "fast"]),
        ({"output": {"n_points": 1}}, ["body", "output", "n_points"], ["n_points"]),
        ({"output": {"series": ["p3"]}}, ["body", "output", "series", 0], ["p3", "allowed"]),
    ],
)
def test_simulate_422_names_field_value_and_range(
    http: httpx.Client, body: dict, loc: list, words: list
) -> None:
    r = http.post("/api/simulate", json=body)
    assert r.status_code == 422, r.text
    items = detail(r)
    assert items[0]["loc"] == loc
    for w in words:
        assert w in items[0]["msg"], items[0]["msg"]


def test_non_finite_and_bad_json_are_422(http: httpx.Client) -> None:
    for text in ('{"params": {"d1": NaN}}', '{"params": {"d1": Infinity}}', '{"params": {"d1": 1e999}}'):
        r = http.post("/api/simulate", content=text, headers={"content-type": "application/json"})
        assert r.status_code == 422, text
        assert "finite" in detail(r)[0]["msg"]
    r = http.post("/api/simulate", content="{not json", headers={"content-type": "application/json"})
    assert r.status_code == 422 and detail(r)[0]["type"] == "json_invalid"


def test_model_error_is_422(http: httpx.Client) -> None:
    # a supply too weak to hold 80 deg: the model says why
    r = http.post("/api/simulate", json={"params": {"p1": "120 kPa"}, "scenario": {"target": "80 deg"}})
    assert r.status_code == 422
    assert "cannot be held" in detail(r)[0]["msg"]


def test_limits(http: httpx.Client) -> None:
    r = http.post("/api/simulate", json={"scenario": {"t_end": 11}})
    assert r.status_code == 422 and detail(r)[0]["loc"] == ["body", "scenario", "t_end"]
    assert "10 s" in detail(r)[0]["msg"]
    r = http.post("/api/simulate", json={"scenario": {"t_end": 1}, "output": {"n_points": 5001}})
    assert r.status_code == 422 and "5000" in detail(r)[0]["msg"]
    r = http.post("/api/simulate", json={"scenario": {"t_end": 1}, "output": {"dt": 1e-4}})
    assert r.status_code == 422 and detail(r)[0]["loc"] == ["body", "output", "dt"]
    big = json.dumps({"params": {}, "pad": "x" * 30_000})
    r = http.post("/api/simulate", content=big, headers={"content-type": "application/json"})
    assert r.status_code == 413 and "20000 bytes" in detail(r)[0]["msg"]


def test_run_wall_time_budget_is_a_clear_422(tmp_path) -> None:
    app = create_app(make_settings(tmp_path, run_wall_time=0.01))
    with TestClient(app) as c:
        # the plain-Python integrator over 30 s of model time takes far longer than 10 ms
        body = {"scenario": {"t_end": 30, "solver": {"method": "LSODA"}}, "output": {"n_points": 2000}}
        r = c.post("/api/simulate", json=body)
    assert r.status_code == 422
    assert "wall-time budget" in r.json()["detail"][0]["msg"]


@pytest.mark.parametrize("curve", ["torque_motor", "flapper", "actuator", "chain", "n_family"])
def test_static_curves(http: httpx.Client, curve: str) -> None:
    r = http.post(f"/api/static/{curve}", json={"n_points": 11})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["name"] == curve and body["units"]
    assert all(len(v) == 11 for v in body["columns"].values())


def test_static_csv_params_and_errors(http: httpx.Client) -> None:
    r = http.post("/api/static/flapper", params={"format": "csv"}, json={"params": {"d1": "0.75 mm"}})
    assert r.status_code == 200 and r.text.split("\n", 1)[1].startswith("gap [m]")  # after the versions
    assert http.post("/api/static/flapper").status_code == 200  # the body is optional
    r = http.post("/api/static/spring", json={})
    assert r.status_code == 422 and detail(r)[0]["loc"] == ["path", "curve"]
    r = http.post("/api/static/chain", json={"params": {"lc0": "5 mm"}})
    assert r.status_code == 422 and "lc0" in detail(r)[0]["msg"]


def test_linearize(http: httpx.Client) -> None:
    r = http.post("/api/linearize", json={"theta": "45 deg", "n_w": 20})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["states"][:3] == ["p2", "y", "v"] and len(body["A"]) == len(body["states"])
    assert body["time_constant"] > 0 and body["dc_gain_theta"] > 0
    assert len(body["bode"]["theta"]["w"]) == 20
    assert all(x < 0 for x in body["poles"]["re"])
    assert body["margins"]["phase_margin_deg"] is not None


def test_linearize_422(http: httpx.Client) -> None:
    for theta in ("0 deg", "95 deg", "abc", 2.0):
        r = http.post("/api/linearize", json={"theta": theta})
        assert r.status_code == 422, theta
        assert detail(r)[0]["loc"] == ["body", "theta"] and "theta" in detail(r)[0]["msg"]
    r = http.post("/api/linearize", json={"theta": "45 deg", "w_min": 10, "w_max": 1})
    assert r.status_code == 422


def test_unknown_route_and_method(http: httpx.Client) -> None:
    assert http.get("/api/nothing").status_code == 404
    assert http.get("/api/simulate").status_code == 405


def test_openapi_and_docs(http: httpx.Client) -> None:
    assert http.get("/docs").status_code == 200
    spec = http.get("/openapi.json").json()
    assert "/api/simulate" in spec["paths"] and "/api/jobs/{job_id}/results" in spec["paths"]


def test_cors_off_by_default_and_configurable(tmp_path) -> None:
    origin = {"Origin": "http://dash.example"}
    with TestClient(create_app(make_settings(tmp_path))) as c:
        assert "access-control-allow-origin" not in c.get("/api/health", headers=origin).headers
    with TestClient(create_app(make_settings(tmp_path, cors_origins=["http://dash.example"]))) as c:
        r = c.get("/api/health", headers=origin)
        assert r.headers["access-control-allow-origin"] == "http://dash.example"
