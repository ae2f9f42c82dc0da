"""Trace-level benchmark (issue 13): a whole preset sweep at each trace level against the same sweep storing
nothing, and the size of what each level stores.

    python benchmarks/bench_trace_levels.py                    # the paper preset (150 runs), 2 workers
    python benchmarks/bench_trace_levels.py --preset smoke     # a quick look
    python benchmarks/bench_trace_levels.py --levels full      # only some levels

The floor is the same runs in the same pool of worker processes, longest first as the sweep orders them,
each simulated by ``truss_des.runner.execute`` with no store at all: the simulation alone. Each level is
then a real ``run_sweep`` into a fresh SQLite file (workers write private run files that the sweep
process merges, as ``truss-des sweep`` does). Each is run once, one after the other, so the ratios come
from one stretch of time on this (shared) machine; the load average and the cores each sweep actually got
are printed next to them. Targets: ``full`` at most 1.25x the floor and 0.8 GB, ``iterations`` at most
1.1x and 30 MB (the paper preset).

Bytes per fired rule are the database file's size over its fired-rule rows (everything in the file
counted: runs, iterations, dictionaries, b-tree pages' free space).
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import sqlite3
import tempfile
import time
from pathlib import Path

from truss_des.runner import execute
from truss_des.sweep import build_spec, load_preset, run_sweep
from truss_des.sweep.executors import make_executor
from truss_des.sweep.sweep import longest_first
from truss_des.trace import TRACE_LEVELS

TARGETS = {"full": (1.25, 800e6), "iterations": (1.10, 30e6)}


def cpu_seconds() -> float:
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def load() -> str:
    return " / ".join(f"{x:.1f}" for x in os.getloadavg())


def simulate_only(config) -> int:
    """One run with nothing stored (in a worker process): its fired-rule count."""
    return execute(config).fired_rules


def floor(spec, workers: int) -> tuple[float, float, int]:
    """Wall time, CPU time and fired rules of the sweep's runs simulated in the same pool, storing nothing."""
    from truss_des.sweep.grid import expand

    runs = longest_first(expand(spec))
    cpu, started = cpu_seconds(), time.perf_counter()
    with make_executor("process", workers) as pool:
        fired = sum(result for _, result in pool.map(simulate_only, [run.config for run in runs]))
    return time.perf_counter() - started, cpu_seconds() - cpu, fired


def stored(spec, workers: int, db: Path) -> tuple[float, float, int]:
    cpu, started = cpu_seconds(), time.perf_counter()
    report = run_sweep(spec, str(db), workers=workers)
    wall = time.perf_counter() - started
    assert not report.failed, [o.error for o in report.failed]
    with sqlite3.connect(db) as connection:
        fired = connection.execute("SELECT COALESCE(SUM(fired_count), 0) FROM iterations").fetchone()[0]
    return wall, cpu_seconds() - cpu, fired


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--levels", default="full,iterations", help=f"comma-separated, of {', '.join(TRACE_LEVELS)}")
    parser.add_argument("--keep", type=Path, help="keep the databases in this directory")
    args = parser.parse_args()
    levels = [level for level in args.levels.split(",") if level]
    folder = Path(tempfile.mkdtemp(prefix="bench-trace-levels-"))
    try:
        print(f"preset {args.preset}, {args.workers} workers; load average before: {load()}")
        spec = build_spec(load_preset(args.preset))
        base, cpu, fired = floor(spec, args.workers)
        print(f"{'nothing stored':15s}: {base:7.1f} s wall  ({cpu / base:.2f} cores used)  {fired:,} fired rules"
              f"  [load {load()}]")
        for level in levels:
            db = folder / f"{level}.db"
            wall, cpu, rows = stored(build_spec(load_preset(args.preset), trace=level), args.workers, db)
            size = db.stat().st_size
            line = (f"{'--trace ' + level:15s}: {wall:7.1f} s wall  ({cpu / wall:.2f} cores used)  "
                    f"{wall / base:5.2f}x the floor  {size / 1e6:8.1f} MB")
            if level == "full":
                line += f"  {size / max(rows, 1):5.1f} bytes per fired rule ({rows:,} rows)"
            target = TARGETS.get(level)
            if target is not None and args.preset == "paper":
                ok = wall / base <= target[0] and size <= target[1]
                line += f"  [target <= {target[0]}x, <= {target[1] / 1e6:.0f} MB: {'ok' if ok else 'MISSED'}]"
            print(line + f"  [load {load()}]")
        if args.keep:
            args.keep.mkdir(parents=True, exist_ok=True)
            for db in folder.glob("*.db"):
                shutil.copy(db, args.keep / db.name)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
