"""Memoisation of pure functions of small arrays: the support polygon changes only when a foot
moves, and its geometry (half-planes, centroid, the polygon shrunk by a margin) is asked for
several times a step.

The cache is keyed on the arguments' values (an array by its shape, dtype and bytes), so a
memoised function is still a function of its arguments' values: a caller cannot tell it from
the plain one, except that the arrays it returns are read-only (they are shared between calls).
"""

from __future__ import annotations

import functools
from collections import OrderedDict
from collections.abc import Callable

import numpy as np


def _freeze(value):
    if isinstance(value, np.ndarray):
        value.flags.writeable = False
    elif isinstance(value, tuple):
        for item in value:
            _freeze(item)
    return value


def _key(value):
    if isinstance(value, np.ndarray):
        return (value.shape, value.dtype.str, value.tobytes())
    return value


def memoize_on_values(maxsize: int = 8) -> Callable:
    """Decorator: remembers the ``maxsize`` most recent results of a pure function whose
    positional arguments are numpy arrays or hashable values (no keyword arguments). Results
    are made read-only (arrays, and arrays in tuples); an exception is not remembered."""

    def decorator(function: Callable) -> Callable:
        cache: OrderedDict = OrderedDict()

        @functools.wraps(function)
        def memoized(*args):
            key = tuple(_key(a) for a in args)
            try:
                cache.move_to_end(key)
                return cache[key]
            except KeyError:
                pass
            value = _freeze(function(*args))
            cache[key] = value
            if len(cache) > maxsize:
                cache.popitem(last=False)
            return value

        memoized.cache_clear = cache.clear  # type: ignore[attr-defined]
        memoized.uncached = function  # type: ignore[attr-defined]
        return memoized

    return decorator
