"""The checked-in OpenAPI schema matches the app's: an API change must be deliberate.

After an intended change, regenerate it with ``python -m server.openapi`` and commit the file.
"""

from __future__ import annotations

import json

from server.openapi import DEFAULT, schema


def test_openapi_schema_has_not_drifted() -> None:
    assert DEFAULT.exists(), "api_tests/openapi.json is missing: run `python -m server.openapi`"
    checked_in = json.loads(DEFAULT.read_text())
    current = json.loads(json.dumps(schema(), sort_keys=True))
    if checked_in != current:
        changed = sorted(
            set(checked_in.get("paths", {})) ^ set(current.get("paths", {}))
            | {
                p
                for p in current.get("paths", {})
                if checked_in.get("paths", {}).get(p) != current["paths"][p]
            }
        )
        changed_models = sorted(
            k
            for k in set(checked_in.get("components", {}).get("schemas", {}))
            | set(current.get("components", {}).get("schemas", {}))
            if checked_in.get("components", {}).get("schemas", {}).get(k)
            != current.get("components", {}).get("schemas", {}).get(k)
        )
        raise AssertionError(
            "the API's OpenAPI schema differs from api_tests/openapi.json "
            f"(paths: {changed or 'none'}; schemas: {changed_models or 'none'}). If the change is "
            "intended, run `python -m server.openapi` and commit api_tests/openapi.json."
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
