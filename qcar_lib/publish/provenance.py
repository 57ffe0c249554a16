"""What made a published file: the reading, the non-default parameters, quick or full, the code version.

:func:`qcar_lib.pipeline.notebook_params.check` calls :func:`record` at the top of every notebook;
:func:`qcar_lib.publish.outputs.write_results` puts :func:`current` into each results JSON as its
``provenance`` block; ``make figures`` (``qcar_lib.pipeline.run_notebooks``) copies it into the
manifest with the hash of every figure. Readers of several results (the site, the
report) call :func:`same_reading` to refuse a mix and :func:`banner` to say loudly
when what they show is not the default full run.

The block::

    {"notebook": "02_pismc",
     "reading": {<every option of qcar_lib.model.options.OPTIONS>: <value used>},
     "options_used": [<the options the notebook has as parameters: all its results can depend on>],
     "default_reading": true,
     "non_default": {<parameter>: <value>},     # parameters (options included) off their default
     "quick": false,
     "code_version": {"git": "v0-12-gabc", "qcar_lib_sha256": "...", "notebook_sha256": "..."}}
"""

from __future__ import annotations

import hashlib
import subprocess
from pathlib import Path

from ..model.options import OPTIONS

__all__ = ["record", "current", "code_version", "library_hash", "file_hash", "same_reading", "banner",
           "is_default", "MixedReadings", "summary_text", "report_heading", "reading_text"]

_CURRENT: dict = {}


class MixedReadings(ValueError):
    """Results made under different readings (or quick and full runs) would be shown side by side."""


def file_hash(path) -> str:
    """sha256 (hex) of the bytes of ``path``."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def library_hash(root: Path | None = None) -> str:
    """sha256 over the paths and bytes of ``qcar_lib/**/*.py`` and ``pyproject.toml``."""
    from .project import repo_root

    root = Path(root) if root else repo_root()
    h = hashlib.sha256()
    for f in sorted((root / "qcar_lib").rglob("*.py")) + [root / "pyproject.toml"]:
        if f.exists():
            h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def _git_describe(root: Path):
    try:
        r = subprocess.run(["git", "describe", "--always", "--dirty", "--abbrev=12"], cwd=root,
                           capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return r.stdout.strip() or None if r.returncode == 0 else None


def code_version(notebook: Path | None = None) -> dict:
    """``git`` (``git describe --always --dirty``, or None), ``qcar_lib_sha256`` and ``notebook_sha256``."""
    from .project import repo_root

    root = repo_root()
    out = {"git": _git_describe(root), "qcar_lib_sha256": library_hash(root)}
    if notebook is not None and Path(notebook).exists():
        out["notebook_sha256"] = file_hash(notebook)
    return out


def _notebook_path(stem: str) -> Path | None:
    from .project import repo_root

    for cand in (Path.cwd() / f"{stem}.ipynb", repo_root() / "notebooks" / f"{stem}.ipynb"):
        if cand.exists():
            return cand
    return None


def record(stem: str, values: dict, defaults: dict, quick: bool) -> dict:
    """Record the provenance of this run of notebook ``stem`` (values parsed by qcar_lib.pipeline.notebook_params)."""
    reading = {k: values.get(k, d) for k, (_, d, _) in OPTIONS.items()}
    non_default = {k: v for k, v in values.items() if k != "quick" and k in defaults and v != defaults[k]}
    prov = {
        "notebook": stem,
        "reading": reading,
        # the options this notebook has as parameters: the only ones its results can depend on
        "options_used": [k for k in OPTIONS if k in defaults],
        "default_reading": all(reading[k] == OPTIONS[k][1] for k in OPTIONS),
        "non_default": non_default,
        "quick": bool(quick),
        "code_version": code_version(_notebook_path(stem)),
    }
    _CURRENT.clear()
    _CURRENT.update(prov)
    return prov


def current(stem: str) -> dict:
    """The provenance recorded for ``stem``; an explicit 'not recorded' block otherwise."""
    if _CURRENT.get("notebook") == stem:
        return dict(_CURRENT)
    return {"notebook": stem, "recorded": False,
            "note": "written outside a notebook run checked by qcar_lib.pipeline.notebook_params.check",
            "code_version": code_version(_notebook_path(stem))}


def summary_text() -> str:
    """One line for a figure's metadata: notebook, reading, non-default parameters, mode, code version."""
    p = _CURRENT
    if not p:
        return "qcar_lib; provenance not recorded (not run through qcar_lib.pipeline.notebook_params.check)"
    nd = ", ".join(f"{k}={v!r}" for k, v in p["non_default"].items()) or "none"
    cv = p["code_version"]
    return (f"qcar_lib notebook {p['notebook']}; reading {'default' if p['default_reading'] else 'NON-DEFAULT'}; "
            f"non-default parameters: {nd}; {'QUICK' if p['quick'] else 'full'} run; code git "
            f"{cv.get('git')} qcar_lib sha256 {cv['qcar_lib_sha256'][:16]}")


def report_heading(stem: str) -> list:
    """Lines heading the verdicts of a report: '(default interpretation)' only when that is true.

    For any other run the heading says NON-DEFAULT and a warning lists the reading's
    differences, the non-default parameters and quick mode (:func:`banner`).
    """
    p = current(stem)
    if is_default(p):
        return ["## Verdicts (default interpretation)"]
    return ["## Verdicts (NON-DEFAULT run: see the warning)", "", banner({stem: p})]


def is_default(prov: dict) -> bool:
    """True for a full run with every parameter at its default."""
    return bool(prov.get("default_reading")) and not prov.get("non_default") and not prov.get("quick") \
        and prov.get("recorded", True)


def same_reading(provs: dict) -> dict | None:
    """Refuse results made under different readings or modes; returns the common block (None if empty).

    ``provs`` maps a label (notebook or file) to its provenance block. Raises
    :class:`MixedReadings` naming which file differs from which, and how. Two blocks are compared
    on the options both notebooks have (``options_used``; every option for a block without it):
    a notebook without ``k_sign`` (01_model) depends on no sign of K, so it agrees with any.

    Examples
    --------
    >>> a = {"reading": {"k_sign": "lqr", "dt": 0.001}, "options_used": ["k_sign", "dt"]}
    >>> b = {"reading": {"k_sign": "as_printed", "dt": 0.001}, "options_used": ["dt"]}
    >>> same_reading({"04": a, "01": b}) is a
    True
    """
    items = [(k, p) for k, p in provs.items() if p]
    if not items:
        return None
    for i, (ref_name, ref) in enumerate(items):
        for name, p in items[i + 1:]:
            a, b = ref.get("reading") or {}, p.get("reading") or {}
            shared = set(ref.get("options_used", set(a) | set(b))) & set(p.get("options_used", set(a) | set(b)))
            diff = {k: (a.get(k), b.get(k)) for k in sorted(shared) if a.get(k) != b.get(k)}
            if diff:
                raise MixedReadings(f"{name} and {ref_name} were made under different readings: "
                                    f"{diff} ({ref_name}'s value, {name}'s value); rerun `make figures` (the "
                                    "same reading for every notebook: docs/side_runs.md)")
            if bool(p.get("quick")) != bool(ref.get("quick")):
                raise MixedReadings(f"{name} (quick={p.get('quick')}) and {ref_name} (quick={ref.get('quick')}) "
                                    "mix quick and full runs; rerun `make figures`")
    return items[0][1]


def reading_text(provs: dict) -> str:
    """The reading a set of results was made under, in one line: each option off its default, or 'default'.

    Examples
    --------
    >>> from qcar_lib.model.options import OPTIONS
    >>> r = {k: o.default for k, o in OPTIONS.items()}
    >>> reading_text({"04": {"reading": r}})
    'the default (literal) reading: every option of qcar_lib.model.options at its default'
    >>> reading_text({"04": {"reading": {**r, "k_sign": "lqr"}, "options_used": ["k_sign"]}})
    'a NON-DEFAULT reading: k_sign=lqr (every other option at its default)'
    """
    off = {}
    for p in provs.values():
        for k, v in ((p or {}).get("reading") or {}).items():
            if k in OPTIONS and k in (p.get("options_used") or OPTIONS) and v != OPTIONS[k].default:
                off[k] = v
    if not off:
        return "the default (literal) reading: every option of qcar_lib.model.options at its default"
    return ("a NON-DEFAULT reading: " + ", ".join(f"{k}={v}" for k, v in sorted(off.items()))
            + " (every other option at its default)")


def banner(provs: dict) -> str:
    """'' for default full runs; else a loud one-paragraph warning (markdown) listing what differs."""
    notes = []
    for name, p in provs.items():
        if not p or is_default(p):
            continue
        bits = []
        if not p.get("recorded", True):
            bits.append("provenance not recorded")
        if p.get("quick"):
            bits.append("QUICK mode (shortened run)")
        nd = {k: v for k, v in (p.get("non_default") or {}).items()}
        if nd:
            bits.append("non-default " + ", ".join(f"{k}={v!r}" for k, v in nd.items()))
        notes.append(f"{name}: " + "; ".join(bits or ["non-default reading"]))
    if not notes:
        return ""
    return ("**WARNING: NOT THE DEFAULT READING.** These results were not made by the default full run: "
            + " | ".join(notes))
