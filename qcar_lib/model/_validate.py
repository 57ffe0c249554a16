"""Input validation helpers: every error names the parameter, its value and what was expected."""

from __future__ import annotations

import ast
import math
import re
from numbers import Integral, Real

import numpy as np

__all__ = ["short", "clip", "MAX_VALUE_CHARS", "read_csv", "csv_numbers", "parse_kind", "require_finite_positive",
           "require_normal_positive", "require_finite",
           "require_array", "require_choice", "require_int", "require_index", "require_rng"]


#: at most this many characters of a value in an error message (an array or a notebook's globals
#: would otherwise bury the message: the issue's 120k-character echo of a rejected value)
MAX_VALUE_CHARS = 200


def short(value, limit: int = MAX_VALUE_CHARS) -> str:
    """``repr(value)`` cut to ``limit`` characters (head ... tail, with the full length), for messages."""
    text = repr(value)
    if len(text) <= limit:
        return text
    keep = max(limit - 40, 20)
    return f"{text[:keep * 3 // 4]} ...[{len(text)} characters]... {text[-(keep // 4):]}"


def clip(text: str, limit: int = 2 * MAX_VALUE_CHARS) -> str:
    """``text`` (a message part, not a value) cut to about ``limit`` characters, saying how long it was."""
    if len(text) <= limit:
        return text
    return f"{text[:limit * 3 // 4]} ...[{len(text)} characters]... {text[-(limit // 4):]}"


def _fmt(value) -> str:
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


def require_finite(name: str, value, unit: str = "") -> float:
    """Return ``value`` as float, or raise ValueError naming ``name`` if it is not finite real."""
    if isinstance(value, bool) or not isinstance(value, (Real, np.floating, np.integer)):
        raise TypeError(f"{name} must be a real number{' in ' + unit if unit else ''}; got {_fmt(value)}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite{' (' + unit + ')' if unit else ''}; got {value!r}")
    return value


def require_finite_positive(name: str, value, unit: str = "") -> float:
    """Return ``value`` as float, or raise ValueError unless it is finite and > 0."""
    value = require_finite(name, value, unit)
    if value <= 0:
        raise ValueError(
            f"{name} must be a finite positive number{' in ' + unit if unit else ''}; got {value!r}"
        )
    return value


def require_normal_positive(name: str, value, unit: str = "") -> float:
    """Return ``value`` as float, or raise ValueError unless it is a positive *normal* float.

    A subnormal (below ``sys.float_info.min`` = 2.2e-308) or a value whose reciprocal overflows
    is no physical quantity: it passes ``> 0`` and then breaks the linear algebra (``mb = 1e-320``
    made ``1/mb`` infinite and scipy raise LinAlgError many cells later).
    """
    value = require_finite_positive(name, value, unit)
    if value < np.finfo(float).tiny or not math.isfinite(1.0 / value):
        raise ValueError(f"{name} must be a positive normal number >= {float(np.finfo(float).tiny)!r}"
                         f"{' ' + unit if unit else ''} (its reciprocal must be finite); got {value!r}")
    return value


def require_array(name: str, value, shape: tuple, finite: bool = True) -> np.ndarray:
    """Return ``value`` as a float array of ``shape`` (``None`` entries free), or raise ValueError."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a numeric array of shape {shape}; got {_fmt(value)}") from exc
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        raise ValueError(f"{name} must have shape {shape}; got shape {arr.shape}")
    if finite and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite; got {_fmt(arr.tolist())}")
    return arr


def require_choice(name: str, value, choices) -> str:
    """Return ``value`` if it is one of ``choices``, else raise ValueError listing them."""
    if value not in choices:
        raise ValueError(f"{name} must be one of {sorted(choices)}; got {_fmt(value)}")
    return value


def require_int(name: str, value, minimum: int = 1) -> int:
    """Return ``value`` as int, or raise TypeError (not an integer; bool is not) / ValueError (below ``minimum``)."""
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise TypeError(f"{name} must be an integer >= {minimum}; got {_fmt(value)}")
    if value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}; got {value!r}")
    return int(value)


def require_index(name: str, value, upper: int) -> int:
    """Return ``value`` as int, or raise TypeError (not an integer) / ValueError (outside ``[0, upper)``)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an integer in [0, {upper}); got {value!r}")
    if not 0 <= int(value) < upper:
        raise ValueError(f"{name} must be in [0, {upper}); got {value!r}")
    return int(value)


def require_rng(rng) -> np.random.Generator:
    """Return ``rng`` if it is a :class:`numpy.random.Generator`, else raise TypeError (nothing is seeded globally)."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError("rng must be a numpy.random.Generator (e.g. numpy.random.default_rng(seed)); "
                        f"got {_fmt(rng)} of type {type(rng).__name__}")
    return rng


def read_csv(path, expect: str):
    """The header and rows of a comma-separated file, checked: ``(header, rows)``.

    A UTF-8 byte-order mark is dropped, blank lines and ``#`` comment lines are skipped;
    refused with a ValueError naming the file and line: text that is not UTF-8, an empty file,
    a header that is not comma-separated (a ``;`` or tab file), a column named twice, a row
    with more or fewer fields than the header. ``expect`` (e.g. ``"columns 't,w'"``) says in
    the messages what the file should hold.

    Parameters
    ----------
    path : pathlib.Path
    expect : str

    Returns
    -------
    header : list of str
        Column names, stripped.
    rows : list of (int, list of str)
        Line number in the file (1 = first) and the fields of each data row.
    """
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: expected UTF-8 text; byte {exc.start} is not") from None
    lines = [(k + 1, ln) for k, ln in enumerate(text.splitlines()) if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise ValueError(f"{path}: the file is empty (no header, no rows); expected a header with {expect}")
    line_no, head = lines[0]
    header = [c.strip() for c in head.split(",")]
    if len(header) == 1:
        sep = next((c for c in (";", "\t", "|") if c in head), None)
        what = f"it looks {sep!r}-separated" if sep else "it has one column"
        raise ValueError(f"{path}, line {line_no}: the header {short(head)} is not comma-separated ({what}); "
                         f"expected {expect} separated by commas")
    dup = sorted({c for c in header if header.count(c) > 1})
    if dup:
        raise ValueError(f"{path}, line {line_no}: column(s) {dup} appear more than once in the header")
    rows = []
    for line_no, line in lines[1:]:
        fields = line.split(",")
        if len(fields) != len(header):
            raise ValueError(f"{path}, line {line_no}: {len(fields)} field(s), the header has {len(header)} "
                             f"({short(header)}); got {short(line)}")
        rows.append((line_no, fields))
    return header, rows


def csv_numbers(path, header, rows, column: str) -> list:
    """The finite numbers of ``column`` of :func:`read_csv`'s rows; ValueError naming file, line and column."""
    k = header.index(column)
    out = []
    for i, (line_no, fields) in enumerate(rows):
        field = fields[k].strip()
        try:
            v = float(field)
        except ValueError:
            v = math.nan
        if not math.isfinite(v):
            raise ValueError(f"{path}, line {line_no} (data row {i + 1}): column {column!r} is {short(field)}, "
                             "not a finite number; expected SI numbers")
        out.append(v)
    return out


# strict parsing of notebook parameters (qcar_lib.pipeline.notebook_params.parse)

_NUM = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?|[+-]?(inf|nan)", re.I)


def _float(v):
    if isinstance(v, bool):
        raise TypeError
    if isinstance(v, (int, float)):
        return float(v)
    if hasattr(v, "dtype") and getattr(v, "shape", None) == ():  # numpy scalar
        return float(v)
    if isinstance(v, str) and _NUM.fullmatch(v.strip()):
        return float(v.strip())
    raise TypeError


def _int(v):
    if isinstance(v, bool):
        raise TypeError
    if isinstance(v, int):
        return v
    f = _float(v)
    if math.isfinite(f) and f == int(f):
        return int(f)
    raise TypeError


def _bool(v):
    if isinstance(v, bool):
        return v
    if isinstance(v, str) and v.strip().lower() in ("true", "false"):
        return v.strip().lower() == "true"
    raise TypeError


def _list(v):
    if isinstance(v, str):
        try:
            v = ast.literal_eval(v.strip())
        except (ValueError, SyntaxError):
            raise TypeError from None
    if isinstance(v, (list, tuple)):
        return list(v)
    raise TypeError


def parse_kind(k: str, value):
    """``value`` (a literal, or the string papermill's ``-p`` gives) as kind ``k``; TypeError if not.

    Strict: ``"false"`` is False, ``"1e-3"`` is 0.001 (YAML 1.1 reads it as a string), a string
    that is neither is refused; an ``int`` is a whole number (1.5 is refused). ``k`` is one of
    'float', 'int', 'bool', 'str', 'floats', 'ints', 'strs' (:class:`qcar_lib.pipeline.notebook_params.Param`).
    """
    if k == "float":
        return _float(value)
    if k == "int":
        return _int(value)
    if k == "bool":
        return _bool(value)
    if k == "str":
        if not isinstance(value, str):
            raise TypeError
        return value
    items = _list(value)
    conv = {"floats": _float, "ints": _int, "strs": lambda s: s if isinstance(s, str) else _raise()}[k]
    return [conv(x) for x in items]


def _raise():
    raise TypeError
