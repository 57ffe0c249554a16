"""Small text renderers for tables shown in notebooks, the README and the replication report."""

from __future__ import annotations

import math

__all__ = ["update_readme", "markdown_table", "fmt", "DISPLAY", "pct_change", "signed_pct", "quantity", "compare_criterion",
           "comparison_sentences"]

#: criterion -> (name in prose, display unit, factor from SI to that unit)
DISPLAY = {
    "body_acceleration": ("body acceleration", "m/s²", 1.0),
    "suspension_travel": ("suspension travel", "cm", 100.0),
    "wheel_deflection": ("wheel deflection", "cm", 100.0),
    "control_force": ("actuator force", "N", 1.0),
    "road_error": ("road-estimate error", "mm", 1000.0),
}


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


#: table columns whose cells name a controller (shown by its label in :func:`markdown_table`)
LABELLED_COLUMNS = ("controller", "series")


def markdown_table(rows: list[dict], columns=None, digits: int = 4) -> str:
    """Render ``rows`` (dicts) as a GitHub-flavoured markdown table.

    In the columns named in :data:`LABELLED_COLUMNS`, a controller's name shows as its
    label (``'pismc'`` as ``'PISMC'``, :func:`qcar_lib.sim.controllers.label`): the data keep the
    names, the reader sees the labels. Other cells (an option's value ``'lqr'``) stay as they are.

    >>> print(markdown_table([{"controller": "lqr", "peak (m)": 0.1021}]))
    | controller | peak (m) |
    |---|---|
    | LQR | 0.1021 |
    """
    from ..sim.controllers import CONTROLLERS, label

    if not rows:
        return "(no rows)"
    columns = list(columns or rows[0].keys())
    head = "| " + " | ".join(_cell(c) for c in columns) + " |"
    sep = "|" + "|".join("---" for _ in columns) + "|"
    def shown(v, column):
        return label(v) if column in LABELLED_COLUMNS and isinstance(v, str) and v in CONTROLLERS else fmt(v, digits)

    body = ["| " + " | ".join(_cell(shown(r.get(c, ""), c)) for c in columns) + " |" for r in rows]
    return "\n".join([head, sep] + body)


def pct_change(value, reference) -> float:
    """``100 (value - reference) / |reference|``, percent; NaN when the reference is 0."""
    value, reference = float(value), float(reference)
    return math.nan if reference == 0 else 100.0 * (value - reference) / abs(reference)


def signed_pct(value, reference, digits: int = 3) -> str:
    """:func:`pct_change` as text with its sign, e.g. ``'+12.3 %'``; whole percent from 1000 % on
    (``'+1071 %'``, not ``'+1.07e+03 %'``); ``'n/a'`` for a zero reference."""
    p = float(pct_change(value, reference))
    if not math.isfinite(p):
        return "n/a"
    sign = "+" if p >= 0 else "−"
    return f"{sign}{abs(p):.0f} %" if abs(p) >= 1000 else f"{sign}{fmt(abs(p), digits)} %"


def quantity(criterion: str, value_si, digits: int = 4) -> str:
    """A value of ``criterion`` (SI) in its display unit, e.g. ``quantity('suspension_travel', 0.0854)
    == '8.54 cm'``."""
    if criterion not in DISPLAY:
        raise ValueError(f"criterion must be one of {sorted(DISPLAY)}; got {criterion!r}")
    _, unit, factor = DISPLAY[criterion]
    return f"{fmt(factor * float(value_si), digits)} {unit}"


def compare_criterion(metrics: dict, criterion: str, subject: str, references=()) -> str:
    """One sentence on ``subject``'s peak and RMS of ``criterion``, against each reference.

    Parameters
    ----------
    metrics : dict
        controller -> criterion -> {"peak": float, "rms": float}, SI (as
        :func:`qcar_lib.sim.metrics.summary` returns).
    criterion : str
        A key of :data:`DISPLAY`.
    subject : str
        The controller described (a key of ``metrics``).
    references : sequence of str
        Controllers it is compared with (keys of ``metrics``).

    Returns
    -------
    str
        e.g. ``'PISMC: peak 11.13 m/s², RMS 1.929 m/s²; against LQR peak +17.8 %, RMS +18.2 %'``.
    """
    for name in (subject, *references):
        if name not in metrics:
            raise ValueError(f"controller {name!r} is not in metrics (has {sorted(metrics)})")
    from ..sim.controllers import label

    m = metrics[subject][criterion]
    text = f"{label(subject)}: peak {quantity(criterion, m['peak'])}, RMS {quantity(criterion, m['rms'])}"
    for ref in references:
        r = metrics[ref][criterion]
        text += f"; against {label(ref)} peak {signed_pct(m['peak'], r['peak'])}, RMS {signed_pct(m['rms'], r['rms'])}"
    return text


def comparison_sentences(metrics: dict, subject: str, references=(), criteria=None) -> str:
    """A markdown bullet list: :func:`compare_criterion` for each criterion (default: all three)."""
    criteria = criteria or ("body_acceleration", "suspension_travel", "wheel_deflection")
    return "\n".join(f"- **{DISPLAY[c][0]}** — {compare_criterion(metrics, c, subject, references)}" for c in criteria)


def update_readme(path, blocks: dict) -> None:
    """Replace each ``<!-- name:start --> ... <!-- name:end -->`` block of the README at ``path``."""
    import re
    from pathlib import Path

    text = Path(path).read_text()
    for name, body in blocks.items():
        pat = re.compile(rf"(<!-- {name}:start -->\n)(.*?)(\n<!-- {name}:end -->)", re.S)
        if not pat.search(text):
            raise ValueError(f"README has no {name} block")
        text = pat.sub(lambda m: m.group(1) + body + m.group(3), text)
    Path(path).write_text(text)
