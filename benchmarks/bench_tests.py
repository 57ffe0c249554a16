"""Time the two test tiers: ``make check`` and ``make test``, N runs each, medians to a committed JSON.

Each run is ``make <target>`` in the checkout, timed from the outside: wall time, the CPU time of
make and everything it started (user + system, from ``getrusage(RUSAGE_CHILDREN)``), the 1-minute
load average before the run (the machine may be shared: CPU beside wall says how much of the wall
time was waiting), pytest's closing line and the session's numba line (tests/conftest.py: the
kernels it compiled instead of loading them from the cache). The medians and every run go to
``benchmarks/test_times.json`` (a target not run keeps its last entry); :func:`markdown` renders them, and ``--docs`` writes that table
into docs/performance.md (block ``test_times``; tests/test_docs.py checks it renders the JSON).

Usage::

    python benchmarks/bench_tests.py [--runs 3] [--targets check test] [--docs]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import statistics
import subprocess
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
JSON = ROOT / "benchmarks" / "test_times.json"
DOCS = ROOT / "docs" / "performance.md"
BLOCK = "test_times"
TARGETS = {"check": 60.0, "test": 180.0}  # s: the targets of issue 26


def one_run(target: str) -> dict:
    """``make <target>`` once; returns wall and CPU seconds, the load average before, pytest's summary."""
    if target not in TARGETS:
        raise ValueError(f"target = {target!r}: expected one of {sorted(TARGETS)}")
    load = os.getloadavg()[0]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from qcar_lib.pipeline.child_group import run_in_group

    # make runs in its own process group: Ctrl-C, SIGTERM or SIGHUP here stops all of it (SIGINT, then TERM, then
    # KILL) and raises child_group.Stopped (a KeyboardInterrupt); SIGTERM here used to leave make check running
    proc = run_in_group(["make", "--no-print-directory", target], cwd=ROOT, stdout=subprocess.PIPE,
                        stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    lines = proc.stdout.splitlines()
    summary = next((ln.strip("= ") for ln in reversed(lines) if re.search(r"\d+ (passed|failed)", ln)), "")
    numba = next((ln for ln in lines if ln.startswith("numba: ")), "")
    return {"target": target, "returncode": proc.returncode, "wall_s": round(wall, 1),
            "cpu_s": round((after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime), 1),
            "load_before": round(load, 2), "summary": summary, "numba": numba[:300],
            "failed": [ln[:300] for ln in lines if ln.startswith(("FAILED", "ERROR"))]}


def measure(targets, runs: int) -> dict:
    """``runs`` runs of each target; returns ``{target: {"runs": [...], "median_wall_s", "median_cpu_s", "failed_runs"}}``.

    A failed run (non-zero exit) is kept in ``runs`` but counts in no median: the medians are over the
    runs that passed (None when none did), and ``failed_runs`` counts the others.
    """
    if runs < 1:
        raise ValueError(f"runs = {runs!r}: expected a whole number >= 1")
    out = {}
    for target in targets:
        done = [one_run(target) for _ in range(runs)]
        ok = [r for r in done if r["returncode"] == 0]
        med = (lambda key: round(statistics.median(r[key] for r in ok), 1) if ok else None)
        out[target] = {"runs": done, "target_s": TARGETS[target], "median_wall_s": med("wall_s"),
                       "median_cpu_s": med("cpu_s"), "failed_runs": len(done) - len(ok)}
    return out


def markdown(data: dict) -> str:
    """The table of docs/performance.md's ``test_times`` block from :func:`measure`'s dict."""
    rows = ["| target | runs | median wall | median CPU (user + sys) | load average before | target | tests | kernels compiled |",
            "|---|---|---|---|---|---|---|---|"]
    for target, d in data.items():
        loads = ", ".join(f"{r['load_before']:.1f}" for r in d["runs"])
        ok = all(r["returncode"] == 0 for r in d["runs"])
        compiled = "none" if all(r["numba"].startswith("numba: no kernel") for r in d["runs"]) else "some (see the JSON)"
        rows.append(f"| `make {target}` | {len(d['runs'])}{'' if ok else ' (a run failed)'} | {d['median_wall_s']:.0f} s "
                    f"| {d['median_cpu_s']:.0f} s | {loads} | {d['target_s']:.0f} s | {d['runs'][-1]['summary']} | {compiled} |")
    return "\n".join(rows)


def _runs(text: str) -> int:
    """``--runs``: a whole number >= 1, else argparse's one-line error naming it (exit 2)."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r:.200}: expected a whole number >= 1")
    return value


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=_runs, default=3, help="runs of each target (>= 1)")
    ap.add_argument("--targets", nargs="+", default=list(TARGETS), choices=list(TARGETS))
    ap.add_argument("--docs", action="store_true", help="write the table into docs/performance.md")
    args = ap.parse_args(argv)
    old = json.loads(JSON.read_text()) if JSON.exists() else {}
    try:
        new = measure(args.targets, args.runs)
    except KeyboardInterrupt as exc:  # Ctrl-C, or child_group.Stopped: SIGTERM/SIGHUP
        import sys

        how = f"stopped by {exc.name}" if getattr(exc, "name", "SIGINT") != "SIGINT" else "interrupted"
        print(f"bench_tests: {how}; the make run was stopped and {JSON.relative_to(ROOT)} left as it was",
              file=sys.stderr)
        raise SystemExit(getattr(exc, "status", 130)) from None
    failed = {t: d for t, d in new.items() if d["failed_runs"]}
    if failed:  # a failed run is no measurement of the tier: nothing is recorded, the failures are said
        import sys

        for t, d in failed.items():
            for r in d["runs"]:
                if r["returncode"]:
                    print(f"bench_tests: make {t} failed (exit {r['returncode']}): {r['summary'] or 'no pytest summary'}"
                          f"{'; ' + r['failed'][0] if r['failed'] else ''}", file=sys.stderr)
        print(f"bench_tests: {sum(d['failed_runs'] for d in failed.values())} run(s) failed; "
              f"{JSON.relative_to(ROOT)} left as it was (a failed run counts in no median)", file=sys.stderr)
        raise SystemExit(1)
    data = {**old, **new}  # a target not measured now keeps its last measurement
    data = {t: data[t] for t in TARGETS if t in data}
    JSON.write_text(json.dumps(data, indent=1) + "\n")
    if args.docs:
        import sys

        sys.path.insert(0, str(ROOT))
        from qcar_lib.publish.md_tables import update_readme

        update_readme(DOCS, {BLOCK: markdown(data)})
    print(markdown(data))


if __name__ == "__main__":
    main()
