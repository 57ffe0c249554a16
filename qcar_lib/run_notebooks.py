"""Execute one notebook with papermill, timed, with a clear message when a cell fails.

Used by ``make figures``: ``python -m qcar_lib.run_notebooks IN OUT [--kernel K] [-p NAME VALUE]``.
The working directory is the notebook's folder; the executed copy (complete,
or partly executed when a cell fails) is written to ``OUT``.

Outputs are staged: the kernel writes its figures and results into a private
folder, and only when every cell has run are they moved into the output
folder (``$QCAR_OUTPUT_DIR`` or the repository root), each by an atomic
rename. A failing run therefore leaves the last good figures and results
untouched, and never a mix of old and new files.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path


def _publish(staging: Path, target: Path) -> int:
    """Move every file of ``staging`` into the same place under ``target``; returns the count."""
    n = 0
    for src in sorted(p for p in staging.rglob("*") if p.is_file()):
        dst = target / src.relative_to(staging)
        dst.parent.mkdir(parents=True, exist_ok=True)
        os.replace(src, dst)
        n += 1
    return n


def main(argv=None) -> int:
    import papermill as pm
    import yaml  # papermill's own dependency; parses -p values as papermill's CLI does

    from .io import output_dir

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("input")
    ap.add_argument("output")
    ap.add_argument("--kernel", default="python3")
    ap.add_argument("-p", nargs=2, action="append", default=[], metavar=("NAME", "VALUE"))
    args = ap.parse_args(argv)
    src, out = Path(args.input).resolve(), Path(args.output).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    params = {name: yaml.safe_load(value) for name, value in args.p}
    target = output_dir()
    target.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".staging-{src.stem}-", dir=target))
    saved = os.environ.get("QCAR_OUTPUT_DIR")
    os.environ["QCAR_OUTPUT_DIR"] = str(staging)  # the kernel inherits it
    print(f"running {src.name} ...", flush=True)
    t0 = time.perf_counter()
    try:
        pm.execute_notebook(str(src), str(out), kernel_name=args.kernel, cwd=str(src.parent),
                            parameters=params, progress_bar=False)
    except pm.PapermillExecutionError as exc:
        print(f"FAILED {src.name}: cell {exc.cell_index} (execution count {exc.exec_count}) raised "
              f"{exc.ename}: {exc.evalue}\n  partly executed copy: {out}\n  the figures and results "
              f"of the last good run are kept", file=sys.stderr)
        shutil.rmtree(staging, ignore_errors=True)
        return 1
    finally:
        if saved is None:
            os.environ.pop("QCAR_OUTPUT_DIR", None)
        else:
            os.environ["QCAR_OUTPUT_DIR"] = saved
    try:
        n = _publish(staging, target)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    print(f"done    {src.name} in {time.perf_counter() - t0:.1f} s ({n} files written)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
