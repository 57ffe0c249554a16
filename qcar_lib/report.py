"""Small text renderers for tables shown in notebooks, the README and the replication report."""

from __future__ import annotations

import math

__all__ = ["markdown_table", "fmt"]


def fmt(value, digits: int = 4) -> str:
    """Format a number with ``digits`` significant figures; other values with ``str``."""
    if isinstance(value, bool) or value is None:
        return str(value)
    if isinstance(value, complex):
        return f"{fmt(value.real, digits)}{'+' if value.imag >= 0 else '-'}{fmt(abs(value.imag), digits)}j"
    if isinstance(value, (int,)) and not isinstance(value, bool):
        return str(value)
    try:
        v = float(value)
    except (TypeError, ValueError):
        return str(value)
    if math.isnan(v):
        return "n/a"
    return f"{v:.{digits}g}"


def _cell(text) -> str:
    """One table cell: ``|`` escaped (it would end the cell), line breaks as spaces."""
    return str(text).replace("|", "\\|").replace("\n", " ")


def markdown_table(rows: list[dict], columns=None, digits: int = 4) -> str:
    """Render ``rows`` (dicts) as a GitHub-flavoured markdown table."""
    if not rows:
        return "(no rows)"
    columns = list(columns or rows[0].keys())
    head = "| " + " | ".join(_cell(c) for c in columns) + " |"
    sep = "|" + "|".join("---" for _ in columns) + "|"
    body = ["| " + " | ".join(_cell(fmt(r.get(c, ""), digits)) for c in columns) + " |" for r in rows]
    return "\n".join([head, sep] + body)
