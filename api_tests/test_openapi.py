"""The checked-in OpenAPI schema matches the app's: an API change must be deliberate.

After an intended change, regenerate it with ``python -m server.openapi`` and commit the file.
"""

from __future__ import annotations

import json

from server.openapi import DEFAULT, STAMP, generator, schema, shape

HOW = "If the change is intended, run `python -m server.openapi` and commit api_tests/openapi.json."


def _diff(a: dict, b: dict) -> list[str]:
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))


def test_openapi_schema_has_not_drifted() -> None:
    assert DEFAULT.exists(), "api_tests/openapi.json is missing: run `python -m server.openapi`"
    checked_in = json.loads(DEFAULT.read_text())
    made_with = checked_in.pop(STAMP, None)
    current = json.loads(json.dumps(schema(), sort_keys=True))
    old, new = shape(checked_in), shape(current)
    assert old == new, (
        f"the API differs from api_tests/openapi.json: routes {_diff(old['paths'], new['paths'])}, "
        f"schemas {_diff(old['schemas'], new['schemas'])}. {HOW}"
    )
    if made_with == generator():  # same generator: every detail (descriptions, ranges, examples)
        assert checked_in == current, (
            f"the OpenAPI details differ from api_tests/openapi.json: paths "
            f"{_diff(checked_in['paths'], current['paths'])}, schemas "
            f"{_diff(checked_in['components']['schemas'], current['components']['schemas'])}. {HOW}"
        )


def test_every_designed_route_is_documented() -> None:
    paths = schema()["paths"]
    for path, method in [
        ("/api/health", "get"),
        ("/api/params", "get"),
        ("/api/simulate", "post"),
        ("/api/simulate/stream", "get"),
        ("/api/simulate/stream", "post"),
        ("/api/static/{curve}", "post"),
        ("/api/linearize", "post"),
        ("/api/jobs", "post"),
        ("/api/jobs/{job_id}", "get"),
        ("/api/jobs/{job_id}", "delete"),
        ("/api/jobs/{job_id}/results", "get"),
    ]:
        assert method in paths[path], (path, method)
        assert "422" in paths[path][method]["responses"] or path in ("/api/health", "/api/params")
