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
from collections import OrderedDict

import numpy as np

__all__ = ["array_memo"]


def _key(value):
    if isinstance(value, np.ndarray):
        return ("nd", value.shape, value.dtype.str, value.tobytes())
    if isinstance(value, (list, tuple)):
        return (type(value).__name__,) + tuple(_key(v) for v in value)
    if isinstance(value, (bool, int, float, complex, str, type(None), np.generic)):
        return (type(value).__name__, value)
    raise TypeError(f"array_memo: an argument of type {type(value).__name__} has no exact key; "
                    "expected arrays, numbers, strings or tuples of them")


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
        store: OrderedDict = OrderedDict()
        stats = {"hits": 0, "misses": 0}

        @functools.wraps(fn)
        def wrapper(*args, **kwargs):
            key = (tuple(_key(a) for a in args), tuple(sorted((k, _key(v)) for k, v in kwargs.items())))
            if key in store:
                store.move_to_end(key)
                stats["hits"] += 1
                return copy.deepcopy(store[key])
            stats["misses"] += 1
            value = fn(*args, **kwargs)
            store[key] = copy.deepcopy(value)
            if len(store) > maxsize:
                store.popitem(last=False)
            return value

        wrapper.cache_info = lambda: {**stats, "size": len(store)}
        wrapper.cache_clear = lambda: (store.clear(), stats.update(hits=0, misses=0))
        return wrapper

    return decorate
