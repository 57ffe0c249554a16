"""Regenerate every generated block of the README and of docs/ from fresh computations.

Each block sits between ``<!-- name:start -->`` and ``<!-- name:end -->`` markers and has a test
that compares it with a fresh computation (tests/test_repo.py, tests/test_controls.py,
tests/test_rho_map.py, tests/test_sensor_lag.py, tests/test_multiverse.py). After a change that
moves a number, ``make docs`` (``python -m qcar_lib.pipeline.docs_blocks``) rewrites them all, so
that no block is edited by hand. The Quick start's output (README) is the output of running the
block itself; docs/performance.md is ``make bench``'s (not rewritten here: it is a measurement), and
docs/multiverse.md's ``multiverse-rate``, ``multiverse-full`` and ``multiverse-cluster`` blocks are rendered
from the files their measurements wrote (:mod:`qcar_lib.studies.multiverse.measured`;
benchmarks/bench_multiverse_cluster.py's benchmarks/multiverse_cluster.json), never rerun here.
"""

from __future__ import annotations

import contextlib
import io
import re
import sys
from pathlib import Path

__all__ = ["quickstart_output", "regenerate", "PAGES"]

#: what :func:`regenerate` rewrites, relative to the checkout
PAGES = ("README.md", "docs/options.md", "docs/controls.md", "docs/claims_over_rho.md", "docs/verdicts.md",
         "docs/multiverse.md")


def quickstart_output(readme_text: str) -> str:
    """What the README's Quick start block prints, by running it.

    Parameters
    ----------
    readme_text : str
        The README's text: its first ```` ```python ```` block after "## Quick start" is run.

    Returns
    -------
    str
        The printed lines.
    """
    part = readme_text.split("## Quick start", 1)[1]
    code = re.search(r"```python\n(.*?)```", part, re.S).group(1)
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        exec(compile(code, "README Quick start", "exec"), {"__name__": "__quickstart__"})
    return buf.getvalue()


def regenerate(root=None, multiverse: bool = True) -> list[str]:
    """Rewrite the generated blocks of :data:`PAGES` under ``root`` (default: the checkout).

    Parameters
    ----------
    root : path, optional
        The checkout.
    multiverse : bool
        Also rerun the A3 subset for docs/multiverse.md (a LocalCluster of 2 workers).

    Returns
    -------
    list of str
        The pages written.
    """
    from ..model import options
    from ..publish.md_tables import update_readme
    from ..publish.outputs import atomic_write_text, repo_root
    from ..studies.chapter5 import rho_map, study, verdicts

    root = Path(root) if root else repo_root()
    done = []
    readme = root / "README.md"
    update_readme(readme, study.readme_blocks())
    shown = "```text\n" + quickstart_output(readme.read_text(encoding="utf-8")) + "```"
    update_readme(readme, {"quickstart": shown})
    done.append("README.md")
    update_readme(root / "docs" / "options.md", {"options": options.options_markdown()})
    update_readme(root / "docs" / "controls.md", study.docs_blocks())
    rho_map.update_docs(root / "docs" / "claims_over_rho.md", rho_map.rho_map())
    atomic_write_text(root / "docs" / "verdicts.md", verdicts.verdicts_page())
    done += ["docs/options.md", "docs/controls.md", "docs/claims_over_rho.md", "docs/verdicts.md"]
    from ..studies.multiverse import measured

    # the engine's measured rates: rendered from the files the measurements wrote (not rerun here)
    update_readme(root / "docs" / "multiverse.md", measured.docs_blocks(root))
    from ..studies.multiverse import cluster

    update_readme(root / "docs" / "multiverse.md", {"multiverse-cluster": cluster.committed_block(root)})
    if multiverse:
        from ..studies.multiverse import figures as mf

        mf.update_docs(root / "docs" / "multiverse.md")
        done.append("docs/multiverse.md")
    return done


if __name__ == "__main__":  # pragma: no cover - the command behind `make docs`
    for page in regenerate(multiverse="--no-multiverse" not in sys.argv[1:]):
        print(f"rewrote {page}")
