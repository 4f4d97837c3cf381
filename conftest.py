"""The suite's first step: fill numba's disk cache once, before the workers start.

The suite runs on xdist workers (pyproject's addopts), and the servers the tests start are
processes too. On a fresh clone numba's cache is empty, and every process that reaches the
compiled path first would compile it for itself (20-60 s of CPU each, at the same time). So the
controller compiles once in a child process (:func:`model.system.warm_up`, which writes the cache)
before any worker starts; every later process loads the cache in about a second. With the cache
already filled, the child only loads it.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent


def pytest_configure(config: pytest.Config) -> None:
    if hasattr(config, "workerinput"):  # an xdist worker: the controller did it
        return
    subprocess.run(
        [sys.executable, "-c", "from model.system import warm_up; warm_up()"], cwd=ROOT, check=False
    )
