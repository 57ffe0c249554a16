"""The multiverse engine's measured speed, rendered for docs/multiverse.md from the files the measurements wrote.

Two measurements, each written by its script and never by hand: ``make bench``'s
``benchmarks/bench_multiverse.py`` (the rate on a fixed sample of whole sibling groups, beside
the batch kernel's rate, in ``benchmarks/bench_multiverse.json`` and under ``multiverse`` in
``results/benchmark.json``) and ``benchmarks/multiverse_full.py`` (the full factorial, in
``benchmarks/multiverse_full.json``). :func:`rate_markdown` and :func:`full_run_markdown` turn them
into the page's generated blocks ``multiverse-rate`` and ``multiverse-full`` (``make docs``).
"""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["RATE_FILE", "FULL_FILE", "rate_markdown", "full_run_markdown", "docs_blocks"]

#: the tracked copies of the two measurements, relative to the checkout
RATE_FILE = Path("benchmarks") / "bench_multiverse.json"
FULL_FILE = Path("benchmarks") / "multiverse_full.json"


def _load(v) -> str:
    return " / ".join(f"{x:.2f}" for x in v)


def rate_markdown(m: dict) -> str:
    """The ``multiverse-rate`` block: ``bench_multiverse``'s entry as a table.

    Parameters
    ----------
    m : dict
        The entry (``benchmarks/bench_multiverse.json``).

    Returns
    -------
    str
        Markdown.
    """
    e, k = m["engine"], m["kernel"]
    lines = [f"Measured by `make bench` (`benchmarks/bench_multiverse.py`) on {m['date']}, {m['cpu_count']} cores, "
             f"load average {_load(m['load_average_before'])} before and {_load(m['load_average_after'])} after "
             f"(1 / 5 / 15 min): {m['sample']['readings']} readings ({m['sample']['description']}), "
             f"{m['sample']['built']} built, median of {e['repeats']} repeats.",
             "",
             "| | value |",
             "|---|---|",
             f"| engine (`evaluate_chunk`), readings/s | {e['readings_per_s']:.1f} |",
             f"| engine, readings per CPU second (one core) | {e['readings_per_cpu_s']:.1f} |",
             f"| reference (`evaluate`, one reading at a time), readings/s | {m['reference']['readings_per_s']:.1f} "
             f"(on {m['reference']['readings']} of them) |"]
    if "readings_per_cpu_s" in m["reference"]:
        lines.append(f"| reference, readings per CPU second | {m['reference']['readings_per_cpu_s']:.1f} |")
    lines += [f"| simulations run per reading | {e['simulations_per_reading']:.2f} |",
              f"| simulations/s the engine reaches | {e['simulations_per_s']:.0f} |",
              f"| batch kernel, stored runs, simulations/s (same loop, same run) | {k['stored_sims_per_s']:.0f} |",
              f"| batch kernel, metrics only, simulations/s | {k['metrics_only_sims_per_s']:.0f} |",
              f"| the engine's share of the stored batch rate | {100 * e['simulations_per_s'] / k['stored_sims_per_s']:.1f} % |",
              f"| the engine's share of the metrics-only batch rate (most of its runs keep metrics only) | "
              f"{100 * e['simulations_per_s'] / k['metrics_only_sims_per_s']:.1f} % |",
              f"| full factorial ({m['n_readings']} readings) predicted at this rate | "
              f"{m['n_readings'] / e['readings_per_s'] / 60:.1f} min (one core at the CPU rate: "
              f"{m['n_readings'] / e['readings_per_cpu_s'] / 60:.1f} min) |"]
    two = m.get("two_processes")
    if two:
        lines.append(f"| engine over two processes started together (half the sample each), readings/s | "
                     f"{two['readings_per_s']:.1f}: the full factorial in {m['n_readings'] / two['readings_per_s'] / 60:.1f} min "
                     f"(two quiet cores at the CPU rate: {m['n_readings'] / (2 * e['readings_per_cpu_s']) / 60:.1f} min) |")
    ac = m.get("all_claims")
    if ac:
        lines.append(f"| every claim (C8, C9 run), one process, on {ac['readings']} of the readings ({ac['built']} built), "
                     f"readings/s | {ac['readings_per_s']:.1f} ({ac['readings_per_cpu_s']:.1f} per CPU second): the full "
                     f"factorial in {m['n_readings'] / ac['readings_per_s'] / 60:.1f} min on one process (two quiet cores at "
                     f"the CPU rate: {m['n_readings'] / (2 * ac['readings_per_cpu_s']) / 60:.1f} min) |")
    if "first_repeat_wall_s" in e:
        lines.append(f"| first repeat (the observers' pole placements made, then kept in the process) | "
                     f"{e['first_repeat_wall_s']:.1f} s against the median's {sorted(r['wall_s'] for r in e['runs'])[len(e['runs']) // 2]:.1f} s |")
    b = m.get("blas")
    if b:
        lines.append(f"| one against two BLAS threads, other core busy ({b['readings']} readings) | "
                     f"{b['one_thread_readings_per_s']:.1f} against {b['two_threads_readings_per_s']:.1f} readings/s |")
    return "\n".join(lines)


def full_run_markdown(record: dict) -> str:
    """The ``multiverse-full`` block: each run of ``benchmarks/multiverse_full.json``.

    Parameters
    ----------
    record : dict
        ``default`` and/or ``all_claims`` -> the entry ``multiverse_full.py`` wrote.

    Returns
    -------
    str
        Markdown.
    """
    lines = ["| claims | command | date | readings | complete | wall time | readings/s | per CPU second | processes | "
             "load average before / after (1 min) | built / failed / unstable |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for key in ("default", "all_claims"):
        e = record.get(key)
        if not e:
            continue
        s = e["statuses"]
        lines.append(f"| {'all (C8, C9 run)' if e['all_claims'] else 'default'} | `{e['command']}` | {e['date']} | "
                     f"{e['readings_done']} of {e['readings_total']} | {'yes' if e['complete'] else 'no'} | "
                     f"{e['wall_time_s'] / 60:.1f} min | {e['readings_per_s']:.1f} | {e['readings_per_cpu_s']:.1f} | "
                     f"{e.get('shards', 1)} | {e['load_average_before'][0]:.2f} / {e['load_average_after'][0]:.2f} | "
                     f"{s['built']} / {s['failed']} / {s['unstable']} |")
    lines.append("")
    lines.append("A quiet core runs the readings at the rate per CPU second; the factorial over `n` quiet cores "
                 "takes about `readings_total / (n x that rate)`.")
    return "\n".join(lines)


def docs_blocks(root) -> dict:
    """``{'multiverse-rate', 'multiverse-full'}`` -> markdown, from the tracked files under ``root`` (absent: left out).

    Parameters
    ----------
    root : path
        The checkout.

    Returns
    -------
    dict
        Block name -> markdown.
    """
    root = Path(root)
    out = {}
    if (root / RATE_FILE).exists():
        out["multiverse-rate"] = rate_markdown(json.loads((root / RATE_FILE).read_text(encoding="utf-8")))
    if (root / FULL_FILE).exists():
        out["multiverse-full"] = full_run_markdown(json.loads((root / FULL_FILE).read_text(encoding="utf-8")))
    return out
