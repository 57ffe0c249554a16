"""Execute one notebook with papermill, timed, with a clear message when a cell fails.

Used by ``make figures``: ``python -m qcar_lib.run_notebooks IN OUT [--kernel K] [-p NAME VALUE]``.
The working directory is the notebook's folder; the executed copy (complete,
or partly executed when a cell fails) is written to ``OUT``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path


def main(argv=None) -> int:
    import papermill as pm

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("input")
    ap.add_argument("output")
    ap.add_argument("--kernel", default="qcar")
    ap.add_argument("-p", nargs=2, action="append", default=[], metavar=("NAME", "VALUE"))
    args = ap.parse_args(argv)
    src, out = Path(args.input).resolve(), Path(args.output).resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    params = {}
    import yaml  # papermill's own dependency; parses -p values as papermill's CLI does

    for name, value in args.p:
        params[name] = yaml.safe_load(value)
    print(f"running {src.name} ...", flush=True)
    t0 = time.perf_counter()
    try:
        pm.execute_notebook(str(src), str(out), kernel_name=args.kernel, cwd=str(src.parent),
                            parameters=params, progress_bar=False)
    except pm.PapermillExecutionError as exc:
        print(f"FAILED {src.name}: cell {exc.cell_index} (execution count {exc.exec_count}) raised "
              f"{exc.ename}: {exc.evalue}\n  partly executed copy: {out}", file=sys.stderr)
        return 1
    print(f"done    {src.name} in {time.perf_counter() - t0:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
