"""A memo for pure numerical functions of arrays: the same inputs, bit for bit, give the stored answer.

Several studies design the same gains many times over (the multiverse of Appendix A3 places the
same observer poles on the same model in many readings; the robustness sweeps solve the same
Riccati equation at every value). :func:`array_memo` keeps the answers of a function whose result
depends on nothing but its arguments: the key is each argument's exact bytes, shape and dtype
(a float by its value), so only an identical call is answered from the memo, and the answer is
returned as a fresh copy (a caller that writes into it changes nothing stored). Exceptions are not
stored: a call that raises is repeated, and raises again.
"""

from __future__ import annotations

import copy
import functools
import threading
from collections import OrderedDict

import numpy as np

__all__ = ["array_memo", "LRU"]


def _key(value):
    if isinstance(value, np.ndarray):
        return ("nd", value.shape, value.dtype.str, value.tobytes())
    if isinstance(value, (list, tuple)):
        return (type(value).__name__,) + tuple(_key(v) for v in value)
    if isinstance(value, (bool, int, float, complex, str, type(None), np.generic)):
        return (type(value).__name__, value)
    raise TypeError(f"array_memo: an argument of type {type(value).__name__} has no exact key; "
                    "expected arrays, numbers, strings or tuples of them")


_MISSING = object()


class LRU:
    """A bounded mapping that evicts the least recently used entry; one lock, so threads can share it.

    The simulator's caches (a loop's matrix exponentials, its signal rows, a road family's bump
    columns, :func:`array_memo`) are module-level and may be reached from several threads at
    once; an unlocked ``OrderedDict`` can lose a key between a lookup and ``move_to_end``.

    Examples
    --------
    >>> c = LRU(2)
    >>> _ = c.put("a", 1); _ = c.put("b", 2); c.get("a")
    1
    >>> _ = c.put("c", 3)       # evicts "b", the least recently used
    >>> c.get("b"), c.get("a"), len(c)
    (None, 1, 2)
    """

    def __init__(self, size: int):
        if isinstance(size, bool) or not isinstance(size, int) or size < 1:
            raise ValueError(f"size must be an integer >= 1; got {size!r}")
        self.size = size
        self._d: OrderedDict = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key, default=None):
        """The value stored for ``key`` (now the most recent), or ``default``."""
        with self._lock:
            value = self._d.get(key, _MISSING)
            if value is _MISSING:
                return default
            self._d.move_to_end(key)
            return value

    def put(self, key, value):
        """Store ``value`` for ``key`` as the most recent entry, evicting beyond ``size``; returns ``value``."""
        with self._lock:
            self._d[key] = value
            self._d.move_to_end(key)
            while len(self._d) > self.size:
                self._d.popitem(last=False)
        return value

    def clear(self) -> None:
        with self._lock:
            self._d.clear()

    def __len__(self) -> int:
        return len(self._d)


def array_memo(maxsize: int = 256):
    """Decorator: remember up to ``maxsize`` answers of a pure function of arrays and numbers.

    Parameters
    ----------
    maxsize : int
        Answers kept (the least recently used goes first), >= 1.

    Returns
    -------
    callable
        The decorator; the wrapped function has ``cache_info()`` (hits, misses, size) and
        ``cache_clear()``.

    Examples
    --------
    >>> calls = []
    >>> @array_memo(maxsize=4)
    ... def double(a):
    ...     calls.append(1)
    ...     return 2 * a
    >>> x = np.array([1.0, 2.0])
    >>> double(x).tolist(), double(x.copy()).tolist(), len(calls)     # the second call is remembered
    ([2.0, 4.0], [2.0, 4.0], 1)
    >>> double(x)[0] = 99.0                                          # the caller's copy, not the memo's
    >>> double(x).tolist(), double(np.array([1.0, 2.0 + 1e-15])).tolist(), len(calls)
    ([2.0, 4.0], [2.0, 4.0], 2)
    >>> double.cache_info()
    {'hits': 3, 'misses': 2, 'size': 2}
    """
    if isinstance(maxsize, bool) or not isinstance(maxsize, int) or maxsize < 1:
        raise ValueError(f"maxsize must be an integer >= 1; got {maxsize!r}")

    def decorate(fn):
        store = LRU(maxsize)
        stats = {"hits": 0, "misses": 0}

        @functools.wraps(fn)
        def wrapper(*args, **kwargs):
            key = (tuple(_key(a) for a in args), tuple(sorted((k, _key(v)) for k, v in kwargs.items())))
            hit = store.get(key, _MISSING)
            if hit is not _MISSING:
                stats["hits"] += 1
                return copy.deepcopy(hit)
            stats["misses"] += 1
            value = fn(*args, **kwargs)
            store.put(key, copy.deepcopy(value))
            return value

        wrapper.cache_info = lambda: {**stats, "size": len(store)}
        wrapper.cache_clear = lambda: (store.clear(), stats.update(hits=0, misses=0))
        return wrapper

    return decorate
