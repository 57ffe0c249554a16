"""How the multiverse scales here (issue 28): in-process, LocalCluster 1 and 2, and separate worker processes.

Runs :func:`qcar_lib.studies.multiverse.cluster.measure` on a fixed sample (the first ``--limit``
readings of the seeded order, default 1,000) and writes the measured numbers to
benchmarks/multiverse_cluster.json; ``make docs`` renders them into docs/multiverse.md. It takes
a few minutes (six runs of the sample), so ``make bench`` does not run it:

    .venv/bin/python benchmarks/bench_multiverse_cluster.py [--limit N] [--chunk-size N]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

OUT = Path(__file__).resolve().parents[1] / "benchmarks" / "multiverse_cluster.json"  # cluster.MEASURED


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--limit", type=int, default=1000, help="readings of the sample (default 1000)")
    ap.add_argument("--chunk-size", type=int, default=None, help="readings per task (default: the run's default)")
    ap.add_argument("--output", type=Path, default=OUT, help=f"the JSON written (default {OUT.name})")
    args = ap.parse_args(argv)
    from qcar_lib.publish.outputs import atomic_write_text, to_jsonable
    from qcar_lib.studies.multiverse import cluster

    data = cluster.measure(limit=args.limit, chunk_size=args.chunk_size)
    atomic_write_text(args.output, json.dumps(to_jsonable(data), indent=2, allow_nan=False) + "\n")
    print(cluster.cluster_markdown(data))
    print(f"wrote {args.output}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
