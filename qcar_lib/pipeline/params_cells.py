"""The notebooks' parameter cells, written from the registry of :mod:`qcar_lib.pipeline.notebook_params`.

Every notebook has three cells that come from the registry and nothing else: the markdown
above the parameters cell (:func:`markdown`: what every parameter does, its unit and default),
the parameters cell itself (:func:`cell_source`: one plain literal per parameter) and the
check right after it (:func:`validation_source`, tagged :data:`VALIDATION_TAG`).
:func:`update_notebooks` rewrites them (``python -m qcar_lib.pipeline.params_cells``). :func:`qcar_lib.pipeline.notebook_params.cell_names` reads,
from the kernel's input history, the names the parameters cell and papermill's injected cell
assigned: what :func:`qcar_lib.pipeline.notebook_params.check` looks for unknown names in (not every global, so a
second Run All in the same kernel is checked like the first).
"""

from __future__ import annotations

from pathlib import Path

from ..model.options import OPTIONS
from .notebook_params import REGISTRY

__all__ = ["cell_source", "markdown", "VALIDATION_TAG", "validation_source", "update_notebooks"]


def _literal(v) -> str:
    import json

    if isinstance(v, str) or (isinstance(v, list) and v and isinstance(v[0], str)):
        return json.dumps(v)
    return repr(v)


def cell_source(stem: str) -> str:
    """A parameters cell for ``stem``: one plain literal per parameter (its default) with its unit."""
    lines = []
    for p in REGISTRY[stem]:
        what = "option (qcar_lib.model.options)" if p.name in OPTIONS else p.description
        lines.append(f"{p.name} = {_literal(p.default)}  # {p.unit}, {what}")
    return "\n".join(lines)


def markdown(stem: str) -> str:
    """The markdown cell above the parameters cell: what every parameter does, its unit and default."""
    rows = ["| name | what it does | unit | default |", "|---|---|---|---|"]
    for p in REGISTRY[stem]:
        if p.name in OPTIONS:
            choices, _, reason = OPTIONS[p.name]
            what = (f"interpretation option ({'a number' if choices is None else 'one of ' + ', '.join(choices)}): "
                    + reason)
        else:
            what = p.description
        unit = {"-": "–"}.get(p.unit, p.unit)
        what = what.replace("|", "\\|")
        rows.append(f"| `{p.name}` | {what} | {unit} | `{_literal(p.default)}` |")
    return ("## Parameters\n\n"
            "Run with other values through `python -m qcar_lib.pipeline.run_notebooks notebooks/" + stem + ".ipynb "
            "build/notebooks/" + stem + ".ipynb -p NAME VALUE` (staged, published all-or-nothing, recorded "
            "in the manifest). The cell after the parameters checks every value against `qcar_lib.pipeline.notebook_params`: "
            "an unknown name, a value of the wrong type (`quick` is true or false; numbers may be given as "
            "`1e-3`) or out of range stops the run with the name, the value and what was expected. Options' "
            "defaults come from `qcar_lib.model.options.OPTIONS`.\n\n" + "\n".join(rows))


VALIDATION_TAG = "parameters-check"


def validation_source(stem: str) -> str:
    """The cell right after the parameters cell (tagged ``parameters-check``)."""
    return ("# every parameter (and any papermill injected) checked against qcar_lib.pipeline.notebook_params; records provenance\n"
            "from qcar_lib.pipeline import notebook_params as params\n\n"
            f"checked = params.check({stem!r}, globals())\n"
            "globals().update(checked.values)")


def update_notebooks(folder=None) -> list:
    """Rewrite, in each notebook, the parameters cell, the markdown above it and the check after it.

    Cell ids are kept and no other cell moves (``python -m qcar_lib.pipeline.params_cells``).
    """
    import nbformat

    from ..publish.outputs import repo_root

    folder = Path(folder) if folder else repo_root() / "notebooks"
    changed = []
    for stem in REGISTRY:
        path = folder / f"{stem}.ipynb"
        nb = nbformat.read(path, as_version=4)
        i = next(k for k, c in enumerate(nb.cells) if "parameters" in c.metadata.get("tags", []))
        before = nbformat.writes(nb)
        if i > 0 and nb.cells[i - 1].cell_type == "markdown":
            nb.cells[i - 1].source = markdown(stem)
        nb.cells[i].source = cell_source(stem)
        nxt = nb.cells[i + 1] if i + 1 < len(nb.cells) else None
        if nxt is None or VALIDATION_TAG not in nxt.metadata.get("tags", []):
            cell = nbformat.v4.new_code_cell(validation_source(stem))
            cell.metadata["tags"] = [VALIDATION_TAG]
            cell.id = f"{nb.cells[i].get('id', 'p')}-check"
            nb.cells.insert(i + 1, cell)
        else:
            nxt.source = validation_source(stem)
        if nbformat.writes(nb) != before:
            nbformat.write(nb, path)
            changed.append(path.name)
    return changed


if __name__ == "__main__":  # regenerate the three cells of every notebook
    print("updated:", update_notebooks() or "nothing")
