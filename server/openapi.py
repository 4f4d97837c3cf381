"""The app's OpenAPI schema, as checked in at ``api_tests/openapi.json``.

Regenerate it after an intended API change::

    python -m server.openapi            # writes api_tests/openapi.json
    python -m server.openapi -          # prints it

``api_tests/test_openapi.py`` fails when the app's schema and the checked-in file differ.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

DEFAULT = Path(__file__).resolve().parent.parent / "api_tests" / "openapi.json"


def schema() -> dict[str, Any]:
    from .app import create_app
    from .settings import Settings

    return create_app(Settings(viser=False)).openapi()


def text() -> str:
    return json.dumps(schema(), indent=2, sort_keys=True, ensure_ascii=False) + "\n"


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
