"""Say whether .venv belongs to this checkout (run by the Makefile, with ``python -I``, before any target).

A checkout moved or copied after ``make venv`` keeps a .venv whose Jupyter kernel (its
``kernel.json``) runs the old folder's python and whose editable install imports ``qcar_lib`` from
the old folder: ``make figures`` then failed deep in warm_kernels.py with ``ModuleNotFoundError``
(the old folder gone), or silently ran the old folder's code (the old folder still there). Prints
nothing when .venv is this checkout's; else one line per mismatch, naming both paths (the
Makefile then rebuilds the editable install and the kernel).
"""

from __future__ import annotations

import importlib.util
import json
import os
import sys
from pathlib import Path


def problems(checkout: Path) -> list[str]:
    """The ways ``sys.prefix`` (the venv) points outside ``checkout``; empty when it is this checkout's.

    Parameters
    ----------
    checkout : pathlib.Path
        The checkout's folder (the Makefile's working folder).

    Returns
    -------
    list of str
        One sentence per mismatch: the kernel's python, the folder ``qcar_lib`` is imported from.
    """
    here = checkout.resolve()
    out = []
    spec = importlib.util.find_spec("qcar_lib")  # under -I: the installed package, not the working folder
    origin = Path(spec.origin).resolve().parent if spec is not None and spec.origin else None
    if origin != here / "qcar_lib":
        out.append(f"its editable install imports qcar_lib from {str(origin) if origin else 'nowhere'!r:.300}, "
                   f"not {str(here / 'qcar_lib')!r:.300}")
    kernel = Path(sys.prefix) / "share" / "jupyter" / "kernels" / "python3" / "kernel.json"
    try:
        argv0 = Path(json.loads(kernel.read_text(encoding="utf-8"))["argv"][0])
    except (OSError, ValueError, KeyError, IndexError, TypeError):
        out.append(f"its Jupyter kernel {str(kernel)!r:.300} is missing or unreadable")
    else:
        if os.path.realpath(argv0.parent.parent) != os.path.realpath(sys.prefix):
            out.append(f"its Jupyter kernel runs {str(argv0)!r:.300}, the python of another folder")
    return out


if __name__ == "__main__":
    found = problems(Path.cwd())
    if found:
        print(f"make: .venv was built for another folder ({'; '.join(found)}): the checkout was moved or copied "
              "after `make venv`. Rebuilding its editable install and kernel here (make venv).")
