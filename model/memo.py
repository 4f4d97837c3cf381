"""A cache for pure functions of the parameters, keyed on the fields a call actually reads.

A Monte Carlo or a map changes a few parameters from case to case, and most of what a run
precomputes depends on others: the linkage inverse and the holding pressure of every opening
depend on the geometry, the spring and the load, not on p1, T2 or d1. A cache keyed on the whole
:class:`~model.params.ServoParams` misses on every case; :func:`by_reads` keys it on the values
of the fields the function read when it ran (through a recording stand-in for the parameters,
derived properties included), so a later call whose parameters agree on those fields gets the
same, read-only, result without running again.

That is sound for a pure function of its arguments: parameters that agree on every field a call
read take the same path through the function, so they read the same fields and give the same
result. A function whose path depends on a field's value (a choice such as ``load_model``) has a
read set for each path; each is tried in turn. A function that asks the parameters for anything
but a field or a property (a method, a dump) is keyed on every field, as a plain cache would be.
"""

from __future__ import annotations

import functools
import operator
import threading
from collections import OrderedDict
from collections.abc import Callable
from typing import Any, TypeVar

from pydantic import BaseModel

R = TypeVar("R")


class _Untracked(Exception):
    """The function asked the parameters for something other than a field or a property."""


class _Recorder:
    """Stands in for a parameter set: hands out its fields and records their names; a property
    is evaluated on the recorder, so the fields it reads are recorded too."""

    __slots__ = ("_names", "_p")

    def __init__(self, p: BaseModel) -> None:
        self._p = p
        self._names: set[str] = set()

    def __getattr__(self, name: str) -> Any:
        cls = type(self._p)
        if name in cls.model_fields:
            self._names.add(name)
            return getattr(self._p, name)
        attr = getattr(cls, name, None)
        if isinstance(attr, property) and attr.fget is not None:
            return attr.fget(self)
        raise _Untracked(name)


def _values_of(names: tuple[str, ...]) -> Callable[[Any], tuple[Any, ...]]:
    """``p -> (p.a, p.b, ...)`` for ``names``, always a tuple (``operator.attrgetter`` in C)."""
    get = operator.attrgetter(*names) if names else (lambda p: ())
    if len(names) == 1:
        return lambda p: (get(p),)
    return get


def by_reads(maxsize: int = 256) -> Callable[[Callable[..., R]], Callable[..., R]]:
    """Decorate ``fn(p, *args)`` (``p`` a frozen pydantic model, ``args`` hashable) with a cache of
    ``maxsize`` results keyed on ``args`` and the values of the fields of ``p`` that ``fn`` read.

    >>> from model.params import ServoParams
    >>> calls = []
    >>> @by_reads()
    ... def area(p):
    ...     calls.append(1)
    ...     return p.A1 * 2.0
    >>> area(ServoParams()) == area(ServoParams(p1=200e3)), len(calls)
    (True, 1)
    """

    def decorate(fn: Callable[..., R]) -> Callable[..., R]:
        # the distinct read sets seen (one per path through fn), each with its getter of the values
        reads: list[tuple[tuple[str, ...], Callable[[Any], tuple[Any, ...]]]] = []
        cache: OrderedDict[tuple[Any, ...], R] = OrderedDict()
        lock = threading.Lock()

        @functools.wraps(fn)
        def cached(p: BaseModel, *args: Any) -> R:
            with lock:
                for names, values in reads:
                    key = (names, args, values(p))
                    if key in cache:
                        cache.move_to_end(key)
                        return cache[key]
            rec = _Recorder(p)
            try:
                out = fn(rec, *args)
                names = tuple(sorted(rec._names))
            except _Untracked:
                out = fn(p, *args)
                names = tuple(type(p).model_fields)
            with lock:
                getter = next((v for n, v in reads if n == names), None)
                if getter is None:
                    getter = _values_of(names)
                    reads.append((names, getter))
                cache[(names, args, getter(p))] = out
                while len(cache) > maxsize:
                    cache.popitem(last=False)
            return out

        cached.cache_clear = cache.clear  # type: ignore[attr-defined]
        return cached

    return decorate
