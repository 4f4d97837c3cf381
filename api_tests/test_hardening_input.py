"""Hardening, bad input: schemathesis over the app's own OpenAPI, and hand-made hostile bodies.

Every route of the schema is fuzzed (valid and invalid inputs: wrong types, unit strings, huge
and negative numbers, missing and extra fields) against a real uvicorn on a loopback port with
tight limits, so that no example can hold the CPU for long. The checks: never a 5xx, and every
4xx is JSON; a 422 names the field in ``loc`` and in ``msg``.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import httpx
import pytest
import schemathesis
from hypothesis import HealthCheck, Phase, settings
from schemathesis import GenerationMode

from server.app import create_app

from .conftest import ThreadServer, make_settings

pytestmark = pytest.mark.hardening

# Examples per route and per mode. Small on purpose: the tier runs on two shared cores; a deeper
# search: HARDENING_FUZZ_EXAMPLES=300 python -m pytest api_tests/test_hardening_input.py
EXAMPLES = int(os.environ.get("HARDENING_FUZZ_EXAMPLES", "30"))

# Limits of the fuzzed server: every example is cheap whatever it asks for.
FUZZ_LIMITS: dict[str, Any] = {
    "max_t_end": 5.0,
    "max_samples": 2000,
    "max_cases": 20,
    "run_wall_time": 3.0,
    "max_body_bytes": 200_000,
    "max_stream_wall_time": 3.0,
    "max_presentations": 100_000,  # the fuzzer starts many; the cap itself is tested in test_presenter
}


def _spec() -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as tmp:
        return create_app(make_settings(Path(tmp), **FUZZ_LIMITS)).openapi()


schema = schemathesis.openapi.from_dict(_spec())
schema.config.generation.update(
    modes=[GenerationMode.POSITIVE, GenerationMode.NEGATIVE],
    max_examples=EXAMPLES,
    no_shrink=True,
    # Hypothesis' example database would make the run depend on earlier runs
    database="none",
)
# schemathesis' coverage phase (every boundary of every field: about 7,000 requests here) is left
# out to keep the tier bounded; the hand-made hostile bodies below cover those edges instead.
schema.config.phases.coverage.enabled = False

# What the fuzzing saw, for docs/reliability.md (printed at the end of the module).
SEEN: dict[str, dict[int, int]] = {}


@pytest.fixture(scope="module")
def fuzz_server(tmp_path_factory: pytest.TempPathFactory):
    settings_ = make_settings(tmp_path_factory.mktemp("fuzz"), **FUZZ_LIMITS)
    with ThreadServer(create_app(settings_)) as srv:
        yield srv
    total = sum(sum(v.values()) for v in SEEN.values())
    print(f"\nschemathesis: {total} requests over {len(SEEN)} operations")
    for op, counts in sorted(SEEN.items()):
        print(f"  {op}: {dict(sorted(counts.items()))}")


def check_error_response(r: Any, where: str = "") -> None:
    """A 4xx is JSON with a ``detail``; a 422's items name the field in ``loc`` and ``msg``."""
    assert r.status_code < 500, f"{where}: {r.status_code} {r.text[:500]}"
    if r.status_code < 400:
        return
    ctype = r.headers.get("content-type", "")
    if isinstance(ctype, list):  # schemathesis' responses keep every value of a header
        ctype = ctype[0] if ctype else ""
    assert ctype.startswith("application/json"), f"{where}: {r.status_code} {ctype} {r.text[:300]}"
    body = json.loads(r.text)
    assert "detail" in body, body
    if r.status_code in (413, 422, 429, 503):
        assert isinstance(body["detail"], list) and body["detail"], body
        for item in body["detail"]:
            assert set(item) >= {"loc", "msg", "type", "input", "ctx"}, item
            assert isinstance(item["msg"], str) and item["msg"], item
            if r.status_code == 422 and item["type"] != "model_error":
                fields = [x for x in item["loc"] if isinstance(x, str) and x not in ("body", "query", "path")]
                # the loc names the field (or the part of the request) that is wrong ...
                assert item["loc"], item
                # ... and so does the message, when the loc is more than "the body"
                if fields:
                    assert any(f in item["msg"] for f in fields) or item["type"] in (
                        "json_invalid",
                        "missing",
                        "extra_forbidden",
                        "union_tag_invalid",
                        "union_tag_not_found",
                        "model_attributes_type",
                        "dict_type",
                    ), item
    else:
        assert isinstance(body["detail"], (str, list)), body


@schema.parametrize()
@settings(
    deadline=None,
    suppress_health_check=list(HealthCheck),
    phases=[Phase.explicit, Phase.generate],
    max_examples=EXAMPLES,
)
def test_fuzz_every_route(case: Any, fuzz_server: ThreadServer) -> None:
    r = case.call(base_url=fuzz_server.url, timeout=60)
    op = f"{case.operation.method.upper()} {case.operation.path}"
    counts = SEEN.setdefault(op, {})
    counts[r.status_code] = counts.get(r.status_code, 0) + 1
    check_error_response(r, op)


def test_fuzzing_leaked_no_run_slot(fuzz_server: ThreadServer) -> None:
    """After the fuzzing (which runs first in this module), every run and stream slot is back."""
    import time

    with httpx.Client(base_url=fuzz_server.url, timeout=30) as c:
        for _ in range(200):
            h = c.get("/api/health").json()
            if h["runs"] == 0:
                break
            time.sleep(0.05)
        assert h["runs"] == 0 and h["live_sessions"] == 0, h
        r = c.post("/api/simulate/stream", json={"scenario": {"t_end": 0.5}, "output": {"n_points": 11}})
        assert r.status_code == 200 and "event: end" in r.text


def test_fuzz_covered_every_route() -> None:
    """The parametrised fuzz test above got one item per documented operation."""
    ops = {f"{m.upper()} {p}" for p, item in _spec()["paths"].items() for m in item}
    assert len(ops) >= 11
    assert {
        "POST /api/simulate",
        "GET /api/simulate/stream",
        "POST /api/jobs",
        "DELETE /api/jobs/{job_id}",
    } <= ops


# --- hand-made hostile inputs ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def http(fuzz_server: ThreadServer):
    with httpx.Client(base_url=fuzz_server.url, timeout=60) as c:
        yield c


RAW = {"content-type": "application/json"}

HOSTILE: list[tuple[str, str, str, list[str]]] = [
    # (route, raw body, field expected in loc, words expected in the message)
    ("/api/simulate", '{"params": {"d1": NaN}}', "d1", ["finite"]),
    ("/api/simulate", '{"params": {"d1": Infinity}}', "d1", ["finite"]),
    ("/api/simulate", '{"params": {"d1": -Infinity}}', "d1", ["finite"]),
    ("/api/simulate", '{"params": {"d1": 1e999}}', "d1", ["finite"]),
    ("/api/simulate", '{"params": {"d1": 1e308}}', "d1", ["range"]),
    ("/api/simulate", '{"params": {"d1": -0.001}}', "d1", ["range"]),
    ("/api/simulate", '{"params": {"d1": "0.75 kg"}}', "d1", ["d1"]),
    ("/api/simulate", '{"params": {"d1": "NaN mm"}}', "d1", ["d1"]),
    ("/api/simulate", '{"params": {"d1": "1e999 mm"}}', "d1", ["d1"]),
    ("/api/simulate", '{"params": {"d1": true}}', "d1", ["d1"]),
    ("/api/simulate", '{"params": {"d1": [1, 2]}}', "d1", ["d1"]),
    ("/api/simulate", '{"params": {"d1": {"$gt": 1}}}', "d1", ["d1"]),
    ("/api/simulate", '{"params": {"nonsense": 1}}', "nonsense", []),
    ("/api/simulate", '{"params": []}', "params", []),
    ("/api/simulate", '{"scenario": {"t_end": -1}}', "t_end", ["t_end"]),
    ("/api/simulate", '{"scenario": {"t_end": 1e300}}', "t_end", ["t_end"]),
    ("/api/simulate", '{"scenario": {"t_end": "3 parsec"}}', "t_end", ["t_end"]),
    ("/api/simulate", '{"scenario": {"kind": "warp"}}', "kind", []),
    ("/api/simulate", '{"scenario": {"target": "1e9 deg"}}', "target", ["target"]),
    ("/api/simulate", '{"output": {"n_points": 99999999999999999999999}}', "n_points", ["limit"]),
    ("/api/simulate", '{"output": {"n_points": -5}}', "n_points", ["n_points"]),
    ("/api/simulate", '{"output": {"dt": 1e-300}}', "dt", ["limit"]),
    ("/api/simulate", '{"output": {"series": ["p2", "nope"]}}', "series", ["nope"]),
    ("/api/simulate", '{"preset": "none-such"}', "preset", []),
    ("/api/simulate", "[]", "body", []),
    ("/api/simulate", '"a string"', "body", []),
    ("/api/simulate", "{not json", "body", []),
    ("/api/simulate/stream", '{"pace": 0}', "pace", []),
    ("/api/simulate/stream", '{"chunk": 0}', "chunk", ["chunk"]),
    ("/api/static/flapper", '{"n_points": 10000000}', "n_points", ["n_points"]),
    ("/api/linearize", '{"theta": "Infinity deg"}', "theta", ["theta"]),
    ("/api/linearize", '{"n_w": 1e12}', "n_w", ["n_w"]),
    (
        "/api/jobs",
        (
            '{"kind": "monte_carlo", "samples": 1000000000, '
            '"tolerances": {"p1": {"dist": "normal", "sigma": 1}}}'
        ),
        "samples",
        ["limit"],
    ),
    ("/api/jobs", '{"kind": "monte_carlo", "samples": -1}', "samples", ["samples"]),
    ("/api/jobs", '{"kind": "sweep", "vary": {"d1": ["1 mm", "NaN"]}}', "d1", ["d1"]),
    ("/api/jobs", '{"kind": "cases", "cases": [{"d1": Infinity}]}', "d1", []),
    ("/api/jobs", '{"kind": "teleport"}', "body", []),
]


@pytest.mark.parametrize(
    ("route", "raw", "field", "words"), HOSTILE, ids=[f"{r}:{b[:30]}" for r, b, _f, _w in HOSTILE]
)
def test_hostile_body_is_a_json_422(
    http: httpx.Client, route: str, raw: str, field: str, words: list[str]
) -> None:
    r = http.post(route, content=raw.encode("utf-8", "surrogateescape"), headers=RAW)
    assert r.status_code == 422, r.text
    check_error_response(r, route)
    items = r.json()["detail"]
    assert any(field in item["loc"] or field in item["msg"] for item in items), items
    for w in words:
        assert any(w in item["msg"] for item in items), (w, items)


def test_hostile_query_strings(http: httpx.Client) -> None:
    cases = [
        ("/api/simulate/stream", {"request": "{nope"}),
        ("/api/simulate/stream", {"request": "[1, 2]"}),
        ("/api/simulate/stream", {"request": '{"params": {"d1": NaN}}'}),
        ("/api/simulate/stream", {"request": "{}", "pace": "-1"}),
        ("/api/simulate/stream", {"request": "x" * 30_000}),
        ("/api/jobs/%00/results", {"format": "xml"}),
    ]
    for path, params in cases:
        r = http.get(path, params=params)
        assert 400 <= r.status_code < 500, (path, params, r.status_code, r.text[:200])
        check_error_response(r, path)
    # bytes that are not UTF-8: FastAPI's body parser answers 400, JSON
    r = http.post("/api/simulate", content=b"\x00\xff\xfe{", headers=RAW)
    assert r.status_code in (400, 422) and "detail" in r.json()
    r = http.post("/api/simulate", params={"format": "exe"}, json={})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["query", "format"]


def test_enormous_bodies_are_413_before_parsing(http: httpx.Client) -> None:
    big = b'{"params": {"d1": "' + b"9" * 1_000_000 + b'"}}'
    r = http.post("/api/simulate", content=big, headers=RAW)
    assert r.status_code == 413
    check_error_response(r)
    assert "200000 bytes" in r.json()["detail"][0]["msg"]

    def chunks():  # no Content-Length: the limit counts what is streamed
        for _ in range(50):
            yield b" " * 10_000

    r = http.post("/api/jobs", content=chunks(), headers=RAW)
    assert r.status_code == 413
    # a deeply nested body inside the limit (the JSON parser's recursion limit) is refused as
    # input (FastAPI's body parser: 400, JSON), not a crash
    nested = "[" * 50_000 + "]" * 50_000
    r = http.post("/api/simulate", content=nested, headers=RAW)
    assert r.status_code in (400, 422) and "detail" in r.json()
    assert http.get("/api/health").status_code == 200


def test_impossible_combinations_inside_the_bounds_say_so(http: httpx.Client) -> None:
    """Each value is inside its range, but together they cannot work: the error says why."""
    r = http.post("/api/simulate", json={"params": {"l1": "5 mm"}})
    assert r.status_code == 422
    msg = r.json()["detail"][0]["msg"]
    assert "linkage cannot assemble" in msg and "l1" in msg
    r = http.post("/api/simulate", json={"params": {"p1": "120 kPa"}, "scenario": {"target": "80 deg"}})
    assert r.status_code == 422
    msg = r.json()["detail"][0]["msg"]
    assert "cannot be held within 0 .. 100 mA" in msg
    r = http.post("/api/linearize", json={"params": {"p1": "120 kPa"}, "theta": "80 deg"})
    assert r.status_code == 422 and "cannot be held" in r.json()["detail"][0]["msg"]
