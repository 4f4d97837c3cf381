"""How the compiled path is compiled: numba's cache keyed on all its sources, no reference counts.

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

Division by zero. The functions are compiled with ``error_model="numpy"``: a division by zero
gives inf or NaN, as numpy's arrays do, instead of raising from inside compiled code. The
integrator rejects a step whose solution is not finite (and retries it smaller), and a run whose
states leave the finite numbers is a :class:`model.system.ModelError`, so nothing is lost; and
no division carries a test of its divisor (2 % of a run). The numbers are otherwise the same, to
the bit. ``tests/test_fast_accuracy.py`` checks a twin's division by zero.

No reference counting. The functions are compiled with ``_nrt=False`` (numba's runtime off):
they allocate nothing (their callers pass every array, :func:`model.rodas4.workspace`), and no
array handed from one compiled function to another then costs an atomic increment and decrement
of its reference count. With the runtime on, those pairs around every inlined helper that takes
an array could not be pruned where the helper branches, and took a third of a run. The option is
numba's internal one (``_nrt``, used by its own test suite); should a numba release drop it,
:data:`NRT` falls back to the runtime being on, which is slower but gives the same numbers.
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
    "rodas4.py",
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


def _nrt_option() -> bool:
    """False (the runtime off) where this numba knows the option, else True."""
    try:
        from numba.core.options import DefaultOptions
    except ImportError:  # pragma: no cover
        return True
    return not hasattr(DefaultOptions, "_nrt")


NRT = _nrt_option()

KEY = cache_key((HERE / name).read_bytes() for name in SOURCES)
CACHE_DIR = os.path.join(cache_base(), f"apu-servo-{KEY}")


def jit(**options: Any) -> Callable[[Callable[..., Any]], Any]:
    """``numba.njit(cache=True, **options)``, its cache in :data:`CACHE_DIR`."""

    def decorate(func: Callable[..., Any]) -> Any:
        saved = getattr(config, "CACHE_DIR")  # noqa: B009 (numba sets its config names at run time)
        setattr(config, "CACHE_DIR", CACHE_DIR)  # noqa: B010
        try:
            return njit(cache=True, _nrt=NRT, error_model="numpy", **options)(func)  # type: ignore[call-overload]
        finally:
            setattr(config, "CACHE_DIR", saved)  # noqa: B010

    return decorate
