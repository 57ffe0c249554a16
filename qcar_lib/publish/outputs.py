"""Where generated files go, and writing them atomically and reproducibly.

Figures go to ``<out>/figures/fig_<chapter>_<number>_<slug>.{png,svg}`` and key
numbers to ``<out>/results/<notebook-stem>.json``. ``<out>`` is the repository
root, or ``$QCAR_OUTPUT_DIR`` when set (the tests point it at ``build/``, so
a quick test run never overwrites the figures of ``make figures``).

Every file is written to a temporary name in the same folder and moved into
place, so an interrupted or failing run never leaves a half-written file, and
figures carry no timestamps (byte-identical on re-runs).
"""

from __future__ import annotations

import json
import math
import os
import re
import tempfile
from pathlib import Path

import numpy as np

from .project import _PACKAGE_DIR, _is_project, repo_root  # noqa: F401  (qcar_lib.publish.outputs.repo_root, as before)

__all__ = ["repo_root", "output_dir", "writable_output_dir", "OutputDirError", "quick_mode", "figure_path", "save_figure", "figure_bytes", "write_results",
           "read_results", "atomic_write_text", "to_jsonable"]


def _current_umask() -> int:
    """The process umask, read without changing it (Linux: /proc/self/status), else set and put back.

    Called when a file is published, never at import: importing this module changes no
    process state.
    """
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)  # no way to read it without setting it: put it back at once
    os.umask(mask)
    return mask


class OutputDirError(ValueError):
    """``$QCAR_OUTPUT_DIR`` (or the repository root) cannot receive the outputs: not a folder, not writable."""


#: what an output folder must be, for the error messages
_OUTPUT_DIR_EXPECTED = ("expected a folder (created if missing) that this user can write, to receive figures/, "
                        "results/ and build/")


def _output_dir_name(env) -> str:
    return f"QCAR_OUTPUT_DIR = {env[:300]!r}" if env is not None else "the output folder (QCAR_OUTPUT_DIR unset: the checkout)"


def output_dir() -> Path:
    """Root for ``figures/`` and ``results/``: ``$QCAR_OUTPUT_DIR``, else :func:`repo_root`.

    Raises :class:`OutputDirError` when ``$QCAR_OUTPUT_DIR`` names an existing file (not a folder).
    """
    env = os.environ.get("QCAR_OUTPUT_DIR")
    if env is None:
        return repo_root()
    # set but empty (an unset shell variable, `QCAR_OUTPUT_DIR=$DIR`) is not unset: it wrote the
    # checkout's default build; `QCAR_OUTPUT_DIR=" "` made a folder named " " in the working directory
    if not env.strip():
        raise OutputDirError(f"{_output_dir_name(env)} is empty or only blanks; {_OUTPUT_DIR_EXPECTED}, or unset it "
                             "for the checkout")
    path = Path(env).resolve()
    if path.exists() and not path.is_dir():
        raise OutputDirError(f"{_output_dir_name(env)} is a file, not a folder; {_OUTPUT_DIR_EXPECTED}")
    return path


def writable_output_dir() -> Path:
    """:func:`output_dir`, created if missing and checked writable (a file is created and removed there).

    Returns
    -------
    pathlib.Path
        The output folder.

    Raises
    ------
    OutputDirError
        Naming ``QCAR_OUTPUT_DIR``, its value and what was expected, when the folder cannot be
        created (a file in its path, a read-only mount, no permission) or written.

    """
    env = os.environ.get("QCAR_OUTPUT_DIR")
    path = output_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=path, prefix=".qcar-write-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputDirError(f"{_output_dir_name(env)} cannot be written ({type(exc).__name__}: "
                             f"{exc.strerror or exc}); {_OUTPUT_DIR_EXPECTED}") from None
    return path


def quick_mode(requested: bool = False) -> bool:
    """True when the caller asks for it or ``$QCAR_QUICK=1`` (set by ``make test``)."""
    if isinstance(requested, str):  # papermill's `-p quick false` gives the string "false"
        if requested.strip().lower() not in ("true", "false"):
            raise ValueError(f"quick must be true or false; got {requested!r}")
        requested = requested.strip().lower() == "true"
    env = os.environ.get("QCAR_QUICK", "").strip()
    if env not in ("", "0", "1"):  # `QCAR_QUICK=true` was a full run (minutes), silently
        raise ValueError(f"QCAR_QUICK = {env!r:.200}: expected 1 (quick mode, as make test sets it), 0 or unset")
    return bool(requested) or env == "1"


def figure_path(chapter, number, slug: str, ext: str = "png") -> Path:
    """``<out>/figures/fig_<chapter>_<number>_<slug>.<ext>``; the slug is lower-case words and _."""
    if not re.fullmatch(r"[a-z0-9_]+", slug):
        raise ValueError(f"slug must be lower-case letters, digits and _; got {slug!r}")
    return output_dir() / "figures" / f"fig_{chapter}_{number}_{slug}.{ext}"


def _atomic_path_write(path: Path, write):
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_current_umask())  # mkstemp makes 0600; published files are ordinary files
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path, text: str) -> Path:
    """Write ``text`` to ``path`` through a temporary file and an atomic rename."""
    path = Path(path)

    def w(tmp):
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)

    _atomic_path_write(path, w)
    return path


def _savefig_laid_out_once(fig, buf, **savefig_kwargs) -> bool:
    """``fig.savefig(buf, **savefig_kwargs)``, the same bytes, with one drawing of the figure instead of two.

    For a figure with a layout engine (ours: constrained layout), matplotlib's
    ``print_figure`` first draws the whole figure into a renderer whose drawing
    calls are no-ops, only so that the layout engine runs at the start of that
    draw (in the saving context: the output format's renderer and dpi), then
    sets the engine to ``'none'`` and draws for real. Here that first draw runs
    the layout engine and nothing else (the step ``Figure.draw`` takes first),
    so the artist tree is traversed once per file; the real draw is untouched.
    This leans on how ``print_figure`` works (matplotlib 3.11,
    ``backend_bases.FigureCanvasBase.print_figure``); tests/test_figure_bytes.py
    checks the bytes against a plain savefig, so a matplotlib that works otherwise is caught.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure to save.
    buf : file-like
        Receives the file's bytes.
    **savefig_kwargs
        Passed on to :meth:`matplotlib.figure.Figure.savefig` (``format``, ``dpi``, ``metadata``).

    Returns
    -------
    bool
        True when the layout-only first draw was used (the figure has a layout
        engine and ``print_figure`` asked for its first draw), False for a plain savefig.

    Examples
    --------
    >>> import io
    >>> from matplotlib.figure import Figure
    >>> fig = Figure(layout="constrained"); _ = fig.subplots().set_title("x (m)")
    >>> _savefig_laid_out_once(fig, io.BytesIO(), format="png")
    True
    """
    from matplotlib.layout_engine import PlaceHolderLayoutEngine

    engine = fig.get_layout_engine()
    if engine is None or isinstance(engine, PlaceHolderLayoutEngine) or "draw" in vars(fig):
        # no layout to run (print_figure makes no first draw), or a draw already overridden: leave it be
        fig.savefig(buf, **savefig_kwargs)
        return False
    figure_draw = type(fig).draw
    layout_only = []

    def draw(renderer):
        if fig.get_layout_engine() is engine:  # print_figure's first draw (drawing disabled)
            layout_only.append(True)
            if fig.get_visible() and fig.axes:  # what Figure.draw does before drawing anything
                try:
                    engine.execute(fig)
                except ValueError:  # as Figure.draw: can occur when resizing a window
                    pass
        else:  # the real drawing: print_figure has set the layout engine to 'none'
            figure_draw(fig, renderer)

    fig.draw = draw  # an instance attribute, as matplotlib's own _get_renderer does
    try:
        fig.savefig(buf, **savefig_kwargs)
    finally:
        del fig.draw
    return bool(layout_only)


def figure_bytes(fig, ext: str, dpi: int, metadata: dict, once: bool = True) -> bytes:
    """The bytes of ``fig`` as a PNG or SVG file, reproducibly (fixed SVG hash salt, glyphs as paths).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    ext : {'png', 'svg'}
        The file format.
    dpi : int
        Dots per inch (PNG pixels; SVG is in points whatever the dpi).
    metadata : dict
        The file's metadata, as :meth:`matplotlib.figure.Figure.savefig` takes it.
    once : bool, default True
        Draw the figure once (:func:`_savefig_laid_out_once`); False for a plain savefig,
        which gives the same bytes with two drawings.

    Returns
    -------
    bytes
        The file's content.

    Examples
    --------
    >>> from matplotlib.figure import Figure
    >>> fig = Figure(layout="constrained"); _ = fig.subplots()
    >>> figure_bytes(fig, "png", 72, {"Software": None})[:4]
    b'\\x89PNG'
    """
    import io as _bytes_io

    import matplotlib  # here, not at the top: the notebook runner imports this module for output_dir

    if ext not in ("png", "svg"):
        raise ValueError(f"ext must be 'png' or 'svg'; got {ext!r}")
    buf = _bytes_io.BytesIO()
    with matplotlib.rc_context({"svg.hashsalt": "qcar", "svg.fonttype": "path"}):
        if once:
            _savefig_laid_out_once(fig, buf, format=ext, dpi=dpi, metadata=metadata)
        else:
            fig.savefig(buf, format=ext, dpi=dpi, metadata=metadata)
    return buf.getvalue()


#: environment variable naming the file where :func:`save_figure` logs how long each file took
#: (``<ext>\t<seconds>\t<file name>`` a line); ``make figures``' runner sets it for each notebook's
#: kernel (``qcar_lib.pipeline.run_notebooks``) and sums the log into the manifest's timings. Unset (a
#: notebook opened in JupyterLab, a test), nothing is logged.
FIGURE_TIMINGS_ENV = "QCAR_FIGURE_TIMINGS"


def _log_figure_time(path: Path, seconds: float) -> None:
    log = os.environ.get(FIGURE_TIMINGS_ENV)
    if log:
        Path(log).parent.mkdir(parents=True, exist_ok=True)
        with open(log, "a", encoding="utf-8") as fh:
            fh.write(f"{path.suffix.lstrip('.')}\t{seconds:.6f}\t{path.name}\n")


def save_figure(fig, chapter, number, slug: str, dpi: int = 120) -> list[Path]:
    """Save ``fig`` as PNG and SVG under its thesis number; returns both paths.

    Metadata that would change between runs (dates, software strings, SVG
    ids) is fixed, so identical figures give identical bytes. Each file costs
    one drawing of the figure (:func:`figure_bytes`), not the two of a plain savefig.
    The time each file takes (drawing, encoding, writing) is logged where
    ``$QCAR_FIGURE_TIMINGS`` says (:data:`FIGURE_TIMINGS_ENV`), if it is set.
    """
    import time

    from . import provenance

    made_by = provenance.summary_text()  # what made the figure, in its own metadata
    paths = []
    for ext, meta in (("png", {"Software": None, "Source": made_by}),
                      ("svg", {"Date": None, "Creator": None, "Description": made_by})):
        t0 = time.perf_counter()
        path = figure_path(chapter, number, slug, ext)
        data = figure_bytes(fig, ext, dpi, meta)
        _atomic_path_write(path, lambda tmp: Path(tmp).write_bytes(data))
        _log_figure_time(path, time.perf_counter() - t0)
        if ext == "png":
            # a ReaderFigure shows exactly these bytes inline (a second rendering can differ: a
            # constrained layout is recomputed on each draw), so the notebook shows the saved file
            fig._qcar_saved_png = data
        paths.append(path)
    return paths


def to_jsonable(obj):
    """Convert numpy scalars/arrays, complex numbers and tuples into JSON-ready values."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (complex, np.complexfloating)):
        return {"re": to_jsonable(float(obj.real)), "im": to_jsonable(float(obj.imag))}
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        return v if math.isfinite(v) else None
    return obj


#: key of wall-clock timings: kept out of the results (they differ between runs), written to
#: ``<out>/build/timings/<stem>.json``; ``make figures`` moves them into the manifest
TIMINGS_KEY = "timings_s"


def write_results(stem: str, data: dict) -> Path:
    """Write ``data`` (SI values, named keys) to ``<out>/results/<stem>.json`` atomically.

    A ``provenance`` block is added (:mod:`qcar_lib.publish.provenance`: reading, non-default
    parameters, quick or full, code version). Wall-clock timings under ``timings_s`` are
    not results: they go to ``<out>/build/timings/<stem>.json``, so that two runs of the
    same code give byte-identical results.
    """
    from . import provenance

    data = dict(data)
    timings = data.pop(TIMINGS_KEY, None)
    data["provenance"] = provenance.current(stem)
    if timings is not None:
        atomic_write_text(output_dir() / "build" / "timings" / f"{stem}.json",
                          json.dumps(to_jsonable(timings), indent=2) + "\n")
    text = json.dumps(to_jsonable(data), indent=2, sort_keys=False, allow_nan=False) + "\n"
    return atomic_write_text(output_dir() / "results" / f"{stem}.json", text)


def read_results(stem: str) -> dict:
    """Read ``<out>/results/<stem>.json``."""
    with open(output_dir() / "results" / f"{stem}.json", encoding="utf-8") as fh:
        return json.load(fh)
