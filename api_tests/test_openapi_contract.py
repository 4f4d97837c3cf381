"""The OpenAPI document is a contract a client can build on: it validates as OpenAPI 3.1, a
client generated from it (openapi-python-client, offline) makes one real call of each kind and
parses every answer, errors included, and schemathesis' stateful mode follows its links (create
a job -> its state -> its results -> cancel) against a real server without a 5xx."""

from __future__ import annotations

import importlib
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx
import pytest

from server.app import create_app
from server.openapi import DEFAULT, STAMP

from .conftest import ThreadServer, make_settings

LIMITS: dict[str, Any] = {"max_t_end": 5.0, "max_samples": 2000, "max_cases": 20}
SC = {"kind": "angle_step", "t_end": 0.3}


def _spec(tmp: Path) -> dict[str, Any]:
    return create_app(make_settings(tmp, **LIMITS)).openapi()


# --- the document ---


def test_the_document_validates_as_openapi_3_1(tmp_path: Path) -> None:
    from openapi_spec_validator import validate

    spec = _spec(tmp_path)
    assert spec["openapi"].startswith("3.1")
    validate(spec)
    checked_in = json.loads(DEFAULT.read_text())
    checked_in.pop(STAMP, None)
    validate(checked_in)
    # itemSchema is an OpenAPI 3.2 keyword: the streams keep it as the extension x-itemSchema
    assert '"itemSchema"' not in json.dumps(spec) and '"x-itemSchema"' in json.dumps(spec)


def test_the_links_lead_from_a_created_job_to_its_operations(tmp_path: Path) -> None:
    spec = _spec(tmp_path)
    ops = {
        op["operationId"]: (method, path)
        for path, item in spec["paths"].items()
        for method, op in item.items()
    }
    links = spec["paths"]["/api/jobs"]["post"]["responses"]["202"]["links"]
    assert {ops[link["operationId"]] for link in links.values()} == {
        ("get", "/api/jobs/{job_id}"),
        ("get", "/api/jobs/{job_id}/results"),
        ("delete", "/api/jobs/{job_id}"),
    }
    assert all(link["parameters"] == {"job_id": "$response.body#/id"} for link in links.values())
    accepted = spec["components"]["schemas"]["JobAccepted"]
    assert "id" in accepted["required"]  # the value the links read is always there


# --- a generated client ---

# openapi-python-client (0.29) names the dict its models' from_dict reads `d`, and a field named
# `D` (LinearizeOut's state-space matrix D) becomes a local `d` that shadows it: the stock client
# fails on the linearize answer (TypeError in LinearizeOut.from_dict). The client here is
# generated with that one name changed in the model template (a copy, patched at test time).
RENAME = [
    ("        d = dict(src_dict)", "        src_ = dict(src_dict)"),
    ("'d.pop(\"'", "'src_.pop(\"'"),
    ("in d.items():", "in src_.items():"),
    (".additional_properties = d\n", ".additional_properties = src_\n"),
]


def _patched_templates(tmp: Path) -> Path:
    import openapi_python_client

    text = (Path(openapi_python_client.__file__).parent / "templates" / "model.py.jinja").read_text()
    for old, new in RENAME:
        assert old in text, f"the generator's model template changed ({old!r}): review the workaround"
        text = text.replace(old, new)
    out = tmp / "templates"
    out.mkdir()
    (out / "model.py.jinja").write_text(text)
    return out


@pytest.fixture(scope="module")
def client_pkg(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """The client openapi-python-client generates from the app's document, imported."""
    tmp = tmp_path_factory.mktemp("client")
    (tmp / "spec.json").write_text(json.dumps(_spec(tmp)))
    (tmp / "config.json").write_text(json.dumps({"post_hooks": []}))  # no formatter run: offline
    tool = Path(sys.executable).with_name("openapi-python-client")
    if not tool.exists():
        pytest.skip("openapi-python-client is not installed (pip install -e '.[test]')")
    cmd = [str(tool), "generate", "--path", "spec.json", "--meta", "none", "--config", "config.json"]
    cmd += ["--output-path", "apu_servo_client", "--fail-on-warning"]
    cmd += ["--custom-template-path", str(_patched_templates(tmp))]
    done = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    sys.path.insert(0, str(tmp))
    try:
        yield importlib.import_module("apu_servo_client")
    finally:
        sys.path.remove(str(tmp))
        for name in [m for m in sys.modules if m.split(".")[0] == "apu_servo_client"]:
            del sys.modules[name]


@pytest.fixture(scope="module")
def contract_server(tmp_path_factory: pytest.TempPathFactory):
    with ThreadServer(create_app(make_settings(tmp_path_factory.mktemp("contract"), **LIMITS))) as srv:
        yield srv


def _api(pkg: Any, module: str) -> Any:
    return importlib.import_module(f"apu_servo_client.api.{module}")


def test_a_generated_client_makes_every_kind_of_call(client_pkg: Any, contract_server: ThreadServer) -> None:
    m = importlib.import_module("apu_servo_client.models")
    client = client_pkg.Client(base_url=contract_server.url, timeout=httpx.Timeout(60.0))

    r = _api(client_pkg, "params.params_api_params_get").sync_detailed(client=client)
    assert r.status_code == 200 and isinstance(r.parsed, m.ParamsOut) and r.parsed.parameters

    sim = _api(client_pkg, "simulate.simulate_route_api_simulate_post")
    r = sim.sync_detailed(client=client, body=m.SimulateRequest.from_dict({"scenario": SC}))
    assert r.status_code == 200 and isinstance(r.parsed, m.SimulateOut), r.content[:300]
    assert r.parsed.series.additional_properties["theta"]
    bad = m.SimulateRequest.from_dict({"params": {"d1": "9 mm"}, "scenario": SC})
    r = sim.sync_detailed(client=client, body=bad)
    assert r.status_code == 422 and isinstance(r.parsed, m.ErrorOut), r.content[:300]
    assert "d1" in r.parsed.detail[0].msg and "allowed range" in r.parsed.detail[0].msg

    stream = _api(client_pkg, "simulate.stream_post_api_simulate_stream_post")
    r = stream.sync_detailed(client=client, body=m.StreamRequest.from_dict({"scenario": SC}))
    assert r.status_code == 200 and b"event: end" in r.content

    static = _api(client_pkg, "static.static_route_api_static_curve_post")
    r = static.sync_detailed("flapper", client=client, body=m.StaticRequest.from_dict({}))
    assert r.status_code == 200 and isinstance(r.parsed, m.StaticOut), r.content[:300]

    lin = _api(client_pkg, "linearize.linearize_route_api_linearize_post")
    r = lin.sync_detailed(client=client, body=m.LinearizeRequest.from_dict({"n_w": 5}))
    assert r.status_code == 200 and isinstance(r.parsed, m.LinearizeOut), r.content[:300]

    jobs = "jobs."
    body = m.CasesJob.from_dict({"kind": "cases", "cases": [{}, {"d1": "0.9 mm"}], "scenario": SC})
    r = _api(client_pkg, jobs + "submit_api_jobs_post").sync_detailed(client=client, body=body)
    assert r.status_code == 202 and isinstance(r.parsed, m.JobAccepted), r.content[:300]
    job_id = r.parsed.id
    get = _api(client_pkg, jobs + "job_state_api_jobs_job_id_get")
    deadline = time.monotonic() + 180
    while (r := get.sync_detailed(job_id, client=client)).parsed.state.value != "done":
        assert isinstance(r.parsed, m.JobOut) and time.monotonic() < deadline, r.content[:300]
        time.sleep(0.1)
    assert r.parsed.progress.done == 2 and r.parsed.priority.value == "batch"
    res = _api(client_pkg, jobs + "job_results_api_jobs_job_id_results_get").sync_detailed(
        job_id, client=client
    )
    assert res.status_code == 200 and isinstance(res.parsed, m.JobResults) and len(res.parsed.rows) == 2
    listing = _api(client_pkg, jobs + "list_jobs_api_jobs_get")
    r = listing.sync_detailed(client=client, limit=10)
    assert (
        r.status_code == 200 and isinstance(r.parsed, m.JobList) and job_id in [j.id for j in r.parsed.jobs]
    )
    r = _api(client_pkg, jobs + "cancel_api_jobs_job_id_delete").sync_detailed(job_id, client=client)
    assert r.status_code == 200 and isinstance(r.parsed, m.JobOut) and r.parsed.state.value == "done"

    # the errors parse into the document's models
    r = get.sync_detailed("no-such-job", client=client)
    assert (
        r.status_code == 404 and isinstance(r.parsed, m.ErrorOut) and "no-such-job" in r.parsed.detail[0].msg
    )
    r = httpx.get(contract_server.url + "/api/jobs", params={"state": "finished"}, timeout=30)
    parsed = m.ErrorOut.from_dict(r.json())
    assert r.status_code == 422 and "'finished'" in parsed.detail[0].msg
    bad_job = m.CasesJob.from_dict({"kind": "cases", "cases": [{"V": "2 L"}]})
    r = _api(client_pkg, jobs + "submit_api_jobs_post").sync_detailed(client=client, body=bad_job)
    assert r.status_code == 422 and isinstance(r.parsed, m.ErrorOut) and "V" in r.parsed.detail[0].msg

    r = _api(client_pkg, "health.health_api_health_get").sync_detailed(client=client)
    assert r.status_code == 200 and isinstance(r.parsed, m.Health)


# --- schemathesis' stateful mode ---

STEPS = 12  # steps per scenario; a scenario is a chain such as create -> state -> results -> cancel
SCENARIOS = 15
SEEN: dict[str, dict[int, int]] = {}


def test_the_stateful_mode_follows_the_links_without_a_5xx(tmp_path: Path) -> None:
    import schemathesis
    from hypothesis import HealthCheck
    from hypothesis import settings as hsettings
    from schemathesis.checks import (
        content_type_conformance,
        not_a_server_error,
        response_schema_conformance,
        status_code_conformance,
    )

    from .test_hardening_input import check_error_response

    CONFORMANCE = [not_a_server_error, status_code_conformance, content_type_conformance]
    CONFORMANCE.append(response_schema_conformance)
    schema = schemathesis.openapi.from_dict(_spec(tmp_path)).include(path_regex="^/api/jobs")
    schema.config.generation.update(database="none")
    with ThreadServer(create_app(make_settings(tmp_path, **LIMITS))) as srv:
        base = schema.as_state_machine()

        class Jobs(base):  # type: ignore[misc, valid-type]
            def get_call_kwargs(self, case: Any) -> dict[str, Any]:
                return {"base_url": srv.url, "timeout": 60}

            def validate_response(self, response: Any, case: Any, **kwargs: Any) -> None:
                op = f"{case.operation.method.upper()} {case.operation.path}"
                counts = SEEN.setdefault(op, {})
                counts[response.status_code] = counts.get(response.status_code, 0) + 1
                check_error_response(response, op)
                if response.status_code == 400 and response.text == "Invalid HTTP request received.":
                    return  # uvicorn refused bytes that are not HTTP, before the app saw them
                # and every answer is what the document says: its status, content type and body
                case.validate_response(response, checks=CONFORMANCE, transport_kwargs=kwargs)

        Jobs.run(
            settings=hsettings(
                max_examples=SCENARIOS,
                stateful_step_count=STEPS,
                deadline=None,
                suppress_health_check=list(HealthCheck),
                database=None,
            )
        )
    total = sum(sum(v.values()) for v in SEEN.values())
    print(f"\nschemathesis stateful: {total} requests over {len(SEEN)} operations")
    for op, counts in sorted(SEEN.items()):
        print(f"  {op}: {dict(sorted(counts.items()))}")
    # the links were followed: a created job's id reached the operations that take one
    assert any(op.startswith("POST /api/jobs") for op in SEEN)
    followed = [op for op in SEEN if "{job_id}" in op]
    assert followed and any(200 in SEEN[op] for op in followed), SEEN
