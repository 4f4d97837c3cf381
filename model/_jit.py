"""numba's on-disk cache, keyed on every source the compiled path is built from.

``njit(cache=True)`` keys a function's cache on its own source file only (its path, modification
time and size). Whatever the function takes from *other* modules, compiled functions it calls or
constants it reads (a global is a compile-time constant to numba), is frozen into the machine code,
and a change there goes unnoticed: the next process loads the stale code.

The compiled path spans several modules (the twins and the hybrid driver in
:mod:`model.compiled`, the integrator in :mod:`model.rodas4`, the modes and events in
:mod:`model.hybrid`, the kinds' law numbers in :mod:`model.kinds`, ``PR_LAMINAR`` in
:mod:`model.flow`), so its functions are decorated with :func:`jit` instead of ``njit``: the same
``njit(cache=True, ...)``, with numba's cache directory pointed, while the function is decorated,
at ``<base>/apu-servo-<key>``, where ``key`` hashes the sources listed in :data:`SOURCES`. A change
to any of them gives a new directory and so a fresh compilation; the other directories are left
alone (another checkout or version may be using them). ``<base>`` is ``NUMBA_CACHE_DIR`` if the
user set it, else this package's ``__pycache__`` (numba's own default place) if it is writable,
else numba's per-user cache directory.

Why a key rather than one module: the integrator belongs in its own module (as scipy's
``integrate/_ivp`` keeps its methods apart from ``solve_ivp``'s events), and each constant belongs
to the module of its meaning (``PR_LAMINAR`` to the flow); a single file holding all compiled code
and every constant it reads is the only other safe layout. numba reads its cache directory when a
function is decorated (the locator is chosen then), so pointing it there and back around the
decoration affects these functions only. ``tests/test_jit_cache.py`` checks that every module a
compiled function reads from is listed here, and that the directory follows the sources and
``NUMBA_CACHE_DIR``.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from numba import njit
from numba.core import config

HERE = Path(__file__).resolve().parent

# every module of model/ that a compiled function takes code or values from (this one included:
# it decides where the cache lives)
SOURCES = (
    "_jit.py",
    "compiled.py",
    "kinds.py",
    "hybrid.py",
    "flow.py",  # PR_LAMINAR, P_FLOOR
    "aero.py",  # RAD2DEG
    "linkage.py",  # ROOT_FLOOR
)


def cache_key(texts: Iterable[bytes]) -> str:
    """A short hash of the compiled path's sources (in :data:`SOURCES` order)."""
    h = hashlib.sha256()
    for text in texts:
        h.update(hashlib.sha256(text).digest())
    return h.hexdigest()[:16]


def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):
            pass
    except OSError:
        return False
    return True


def cache_base() -> str:
    """Where the keyed directories go: the user's NUMBA_CACHE_DIR, else next to the code."""
    user = os.environ.get("NUMBA_CACHE_DIR", "")
    if user:
        return user
    in_tree = HERE / "__pycache__"
    if _writable(in_tree):
        return str(in_tree)
    from numba.misc.appdirs import AppDirs

    return AppDirs(appname="numba", appauthor=False).user_cache_dir


KEY = cache_key((HERE / name).read_bytes() for name in SOURCES)
CACHE_DIR = os.path.join(cache_base(), f"apu-servo-{KEY}")


def jit(**options: Any) -> Callable[[Callable[..., Any]], Any]:
    """``numba.njit(cache=True, **options)``, its cache in :data:`CACHE_DIR`."""

    def decorate(func: Callable[..., Any]) -> Any:
        saved = getattr(config, "CACHE_DIR")  # noqa: B009 (numba sets its config names at run time)
        setattr(config, "CACHE_DIR", CACHE_DIR)  # noqa: B010
        try:
            return njit(cache=True, **options)(func)
        finally:
            setattr(config, "CACHE_DIR", saved)  # noqa: B010

    return decorate
