"""The first start: serve on the reference (scipy) path while the compiled path compiles elsewhere.

Compiling the model's fast path (numba, :mod:`model.compiled`) takes 20-30 s the first time on a
machine; later processes load it from numba's disk cache in well under a second. So that a fresh
install answers at once, the server does not compile in its own process: :func:`start` runs
:func:`model.system.warm_up` in a child process, which compiles and fills the disk cache, and then
loads the compiled functions from that cache in a background thread of the server. Until then
:func:`scenario_for` moves the scenarios of the compiled path to scipy's LSODA over the reference
right-hand side (the same model, about 20 ms a run), and :func:`solver_path` says which path
answers; each result and ``GET /api/health`` report it as ``solver_path``.

The state is the process's, not an app's: compiled functions, once loaded, serve every app in the
process, and one warm-up at a time is enough.
"""

from __future__ import annotations

import gc
import logging
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Literal

from model import Scenario
from model.system import COMPILED_METHOD

log = logging.getLogger("apu_servo")

SolverPath = Literal["compiled", "scipy"]
REFERENCE_METHOD = "LSODA"  # the stiff scipy integrator the reference path uses while compiling
# the child compiles, and exits should the server go away first (it would compile for no one)
CHILD = """
import os, threading, time
parent = os.getppid()
def watch():
    while os.getppid() == parent:
        time.sleep(0.5)
    os._exit(1)
threading.Thread(target=watch, daemon=True).start()
from model.system import warm_up
warm_up()
"""
ROOT = Path(__file__).resolve().parent.parent  # the child imports the same model package (cwd first)

_ready = threading.Event()
_lock = threading.Lock()
_thread: threading.Thread | None = None


def solver_path() -> SolverPath:
    """``"compiled"`` once the fast path is loaded in this process, else ``"scipy"``."""
    return "compiled" if _ready.is_set() else "scipy"


def ready() -> bool:
    return _ready.is_set()


def scenario_for(sc: Scenario) -> Scenario:
    """The scenario as the server runs it now: the compiled path's moves to LSODA until it is ready."""
    if sc.solver.method != COMPILED_METHOD or _ready.is_set():
        return sc
    return sc.model_copy(update={"solver": sc.solver.model_copy(update={"method": REFERENCE_METHOD})})


def path_of(method: str) -> SolverPath:
    """The path a run of ``method`` took."""
    return "compiled" if method == COMPILED_METHOD else "scipy"


def settle_heap() -> None:
    """Move what the process holds now (the imported libraries, the compiled model) out of the
    garbage collector's view (``gc.freeze``).

    A request that allocates many containers (a JSON body nested 50,000 deep parses a thousand
    lists before it is refused) triggers collections; every so often one is a full collection,
    which walked the whole heap of numpy, scipy, numba and pydantic objects: a 120-200 ms pause
    of the event loop, health included. Frozen, those objects are skipped: the same collection
    takes well under a millisecond. Called once the app has started and again once the compiled
    path has loaded.
    """
    gc.collect()
    gc.freeze()


def start() -> None:
    """Make the compiled path ready in the background (once per process; returns at once)."""
    global _thread
    with _lock:
        if _ready.is_set() or (_thread is not None and _thread.is_alive()):
            return
        _thread = threading.Thread(target=_warm, name="apu-servo-compile", daemon=True)
        _thread.start()


def wait(timeout: float | None = None) -> bool:
    """Block until the compiled path is ready (or ``timeout`` passes); whether it is."""
    return _ready.wait(timeout)


def cached_machine_code() -> int:
    """How many compiled functions' machine code numba's disk cache holds for this version of
    the compiled path (its ``.nbc`` files, one per compiled signature)."""
    from model._jit import CACHE_DIR

    folder = Path(CACHE_DIR)
    return sum(1 for _ in folder.rglob("*.nbc")) if folder.is_dir() else 0


def _warm() -> None:
    from model.system import warm_up

    t0 = time.monotonic()
    try:
        before = cached_machine_code()
        # the child compiles and writes numba's disk cache; it holds nothing in this process
        done = subprocess.run(
            [sys.executable, "-c", CHILD], cwd=ROOT, capture_output=True, text=True, check=False
        )
        if done.returncode != 0:
            log.warning("compiling the fast path in a child process failed: %s", done.stderr[-2000:])
        took = time.monotonic() - t0
        if cached_machine_code() > before:  # the child compiled (the cache had none, or not all)
            log.warning("compiled the model's fast path in %.0f s (cached on disk for later starts)", took)
        else:
            log.info("the model's fast path was in the disk cache (checked in %.1f s)", took)
        warm_up()  # loads from the cache the child filled (or, had it failed, compiles here)
        settle_heap()
        _ready.set()
        log.info("the compiled path is ready (%.1f s after the start)", time.monotonic() - t0)
    except Exception:  # never fatal: the reference path keeps serving
        log.exception("warming up the model's compiled path failed; the scipy path serves")
