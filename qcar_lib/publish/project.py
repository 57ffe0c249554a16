"""The project folder: the checkout qcar_lib lives in, where figures/, results/ and docs/ are.

Split from :mod:`qcar_lib.publish.outputs` (issue 26) so that :mod:`qcar_lib.publish.provenance`
and :mod:`qcar_lib.publish.outputs` both import it without importing each other.
"""

from __future__ import annotations

import re
from pathlib import Path

__all__ = ["repo_root"]


_PACKAGE_DIR = Path(__file__).resolve().parents[1]  # the qcar_lib folder (this file is in qcar_lib/publish/)


def _is_project(folder: Path) -> bool:
    """True when ``folder`` is a checkout of this project (its pyproject.toml names qcar_lib)."""
    try:
        text = (folder / "pyproject.toml").read_text(encoding="utf-8")
    except OSError:
        return False
    return re.search(r'^name\s*=\s*"qcar_lib"', text, re.M) is not None


def repo_root() -> Path:
    """The project folder: the one qcar_lib lives in (editable install, checkout), else the
    nearest one at or above the working directory; a clear error when there is none.

    A regular ``pip install .`` puts qcar_lib in site-packages, which is no place for figures.
    """
    for folder in (_PACKAGE_DIR.parent, Path.cwd(), *Path.cwd().parents):
        if _is_project(folder):
            return folder
    raise RuntimeError(
        f"qcar_lib is installed in {_PACKAGE_DIR.parent} (not a checkout of the project) and the working "
        f"directory {Path.cwd()} is not inside one; set QCAR_OUTPUT_DIR to the folder that should receive "
        "figures/ and results/, or run from the project folder")
