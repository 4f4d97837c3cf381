"""The app's OpenAPI schema, as checked in at ``api_tests/openapi.json``.

Regenerate it after an intended API change::

    python -m server.openapi            # writes api_tests/openapi.json
    python -m server.openapi -          # prints it

``api_tests/test_openapi.py`` fails when the app's schema and the checked-in file differ. The file
records the FastAPI and pydantic versions that generated it (``x-generated-with``): with other
versions the test compares the API's shape (:func:`shape`: routes, parameters, bodies, status
codes, schema fields and types) rather than every generated detail.
"""

from __future__ import annotations

import json
import sys
from importlib.metadata import version
from pathlib import Path
from typing import Any

DEFAULT = Path(__file__).resolve().parent.parent / "api_tests" / "openapi.json"
STAMP = "x-generated-with"


SSE_ITEM = "x-itemSchema"


def conform(spec: dict[str, Any]) -> dict[str, Any]:
    """Make the app's document valid OpenAPI 3.1 (in place, and returned).

    FastAPI describes a streamed response (SSE, JSON lines) by ``itemSchema``, a keyword of
    OpenAPI 3.2, under its ``"openapi": "3.1.0"`` header, which validators refuse. Here such a
    content gets a 3.1 ``schema`` (the stream is text) and keeps the item schema as the extension
    ``x-itemSchema``, which 3.1 allows and a reader of 3.2 recognises.
    """
    for ops in spec.get("paths", {}).values():
        for op in ops.values():
            for resp in op.get("responses", {}).values() if isinstance(op, dict) else ():
                for content in resp.get("content", {}).values():
                    if "itemSchema" in content:
                        content[SSE_ITEM] = content.pop("itemSchema")
                        content.setdefault(
                            "schema",
                            {"type": "string", "description": "A stream of items (see x-itemSchema)."},
                        )
    return spec


def schema() -> dict[str, Any]:
    from .app import create_app
    from .settings import Settings

    return create_app(Settings(viser=False)).openapi()


def generator() -> dict[str, str]:
    return {pkg: version(pkg) for pkg in ("fastapi", "pydantic")}


def text() -> str:
    return json.dumps({**schema(), STAMP: generator()}, indent=2, sort_keys=True, ensure_ascii=False) + "\n"


def _type(s: Any) -> Any:
    if not isinstance(s, dict):
        return None
    if "$ref" in s:
        return s["$ref"].rsplit("/", 1)[-1]
    for key in ("anyOf", "oneOf", "allOf"):
        if key in s:
            return sorted(str(_type(x)) for x in s[key])
    if s.get("type") == "array":
        return ["array", _type(s.get("items"))]
    if "enum" in s:
        return ["enum", *sorted(map(str, s["enum"]))]
    if "const" in s:
        return ["const", str(s["const"])]
    return s.get("type")


def shape(spec: dict[str, Any]) -> dict[str, Any]:
    """What a client depends on: routes, methods, parameters, bodies, statuses, fields and types."""
    paths = {}
    for path, ops in spec.get("paths", {}).items():
        for method, op in ops.items():
            body = op.get("requestBody", {}).get("content", {})
            paths[f"{method.upper()} {path}"] = {
                "parameters": sorted(
                    (p["name"], p["in"], bool(p.get("required"))) for p in op.get("parameters", [])
                ),
                "body": {ct: _type(c.get("schema")) for ct, c in body.items()},
                "responses": sorted(op.get("responses", {})),
            }
    models = {}
    for name, s in spec.get("components", {}).get("schemas", {}).items():
        props = s.get("properties", {})
        models[name] = {
            "fields": {k: _type(v) for k, v in props.items()},
            "required": sorted(s.get("required", [])),
        }
    return {"paths": paths, "schemas": models}


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    out = args[0] if args else str(DEFAULT)
    if out == "-":
        sys.stdout.write(text())
    else:
        Path(out).write_text(text())
        print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
