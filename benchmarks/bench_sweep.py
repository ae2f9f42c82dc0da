"""Sweep benchmark: wall time of the smoke preset, speed-up of 2 workers over 1 on a 20-run sample of the
paper grid, the projected time of the full paper preset (150 runs), and — with ``--transports`` — the
measurement behind how SQLite sweeps move a finished run from a worker to the database.

    python benchmarks/bench_sweep.py                 # smoke + 20-run sample with 1 and 2 workers
    python benchmarks/bench_sweep.py --transports    # also: pickled records vs a worker's SQLite file
    python benchmarks/bench_sweep.py --full          # also: the whole paper preset once, trace stored

The sample is the paper grid restricted to 5 and 10 HOSVs and 2 seeds (5 methods x 2 x 2 = 20 runs):
its mean team size, 7.5, is the full grid's, so 150/20 of its time projects the full preset. Every
figure is wall time on this machine with whatever else is running on it; the load average is printed
next to the figures because a busy machine makes every speed-up look worse than it is.
"""

from __future__ import annotations

import argparse
import os
import pickle
import resource
import shutil
import tempfile
import time
from pathlib import Path

from truss_des.config import build_config
from truss_des.db.merge import merge_run
from truss_des.db.store import open_store
from truss_des.runner import execute
from truss_des.sweep import build_spec, load_preset, run_sweep
from truss_des.sweep.worker import RunTask, compute

TARGET_SPEEDUP = 1.7


def sample_spec():
    data = load_preset("paper")
    data["grid"] = {**data["grid"], "hosv": [5, 10]}
    return build_spec(data, seeds=2, name="paper-sample-20")


def cpu_seconds() -> float:
    """CPU time of this process and of its finished children (the pool's workers, once shut down)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def timed_sweep(spec, folder: Path, label: str, **options) -> tuple[float, int]:
    """Run a sweep into a fresh file; print how many cores it actually got (CPU time / wall time).

    On a machine shared with other work a 2-worker sweep may get far less than 2 cores; the
    cores-used figure tells a slow machine from a slow sweep.
    """
    db = folder / f"{label}.db"
    cpu = cpu_seconds()
    report = run_sweep(spec, str(db), **options)
    cpu = cpu_seconds() - cpu
    assert not report.failed, [o.error for o in report.failed]
    print(f"  [{label}: {report.wall_time:.1f} s wall, {cpu:.1f} s CPU = {cpu / report.wall_time:.2f} cores used]")
    return report.wall_time, db.stat().st_size


def load() -> str:
    try:
        return " / ".join(f"{x:.1f}" for x in os.getloadavg())
    except OSError:  # pragma: no cover - not on this platform
        return "n/a"


def _busy(_: int = 0) -> float:
    started = time.perf_counter()
    count = 0
    while count < 20_000_000:
        count += 1
    return time.perf_counter() - started


def ceiling(workers: int) -> float:
    """The speed-up ``workers`` independent CPU-bound processes get on this machine right now.

    The issue measured 1.83-1.92x for two on an idle machine; on a machine other work is using, this
    is the honest yardstick for the sweep's own speed-up.
    """
    import multiprocessing

    with multiprocessing.get_context("spawn").Pool(workers) as pool:
        pool.map(_busy, range(workers))  # start-up, imports
        alone = pool.apply(_busy)
        together = pool.map(_busy, range(workers))
    return workers * alone / max(together)


def transports(folder: Path) -> None:
    """One large run (method e, 10 HOSVs): what each transport costs the worker and the sweep process."""
    config = build_config({"hosv": 10, "learning": {"method": "e"}})
    started = time.perf_counter()
    with open_store(str(folder / "direct.db")) as store:
        result = execute(config, store, run_key="direct")
    direct = time.perf_counter() - started
    print(f"\none run, method e, 10 HOSVs: {result.fired_rules} fired rules, {result.summary.iterations} iterations")
    print(f"  in-process, stored directly:          {direct:6.2f} s")

    started = time.perf_counter()
    outcome = compute(RunTask("records", config, None, "records"))
    blob = pickle.dumps(outcome, protocol=pickle.HIGHEST_PROTOCOL)
    worker = time.perf_counter() - started
    started = time.perf_counter()
    back = pickle.loads(blob)
    with open_store(str(folder / "records.db")) as store:
        run_id = store.begin_run(config, run_key="records")
        for record in back.records:
            store.add_iteration(run_id, record)
        store.finish_run(run_id, back.summary, "complete", back.wall_time)
    parent = time.perf_counter() - started
    print(f"  'records': worker {worker:6.2f} s, sweep process {parent:6.2f} s "
          f"(unpickle + write; {len(blob) / 1e6:.1f} MB pickled)")

    compute(RunTask("warm", config, None, "file", scratch=str(folder)))  # the per-process schema template
    started = time.perf_counter()
    outcome = compute(RunTask("file", config, None, "file", scratch=str(folder)))
    worker = time.perf_counter() - started
    size = Path(outcome.part).stat().st_size
    started = time.perf_counter()
    with open_store(str(folder / "file.db")) as store:
        run_id = store.begin_run(config, run_key="file")
        merge_run(store.database, Path(outcome.part), run_id)
    parent = time.perf_counter() - started
    print(f"  'file':    worker {worker:6.2f} s, sweep process {parent:6.2f} s "
          f"(begin_run + merge; {size / 1e6:.1f} MB file, {len(pickle.dumps(outcome))} B pickled)")
    print("  the sweep process is the serial part: with 2 workers it must keep up with 2 runs at a time")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--transports", action="store_true", help="also measure the record and file transports")
    parser.add_argument("--full", action="store_true", help="also run the whole paper preset once (150 runs)")
    parser.add_argument("--workers", type=int, default=2, help="the parallel worker count to compare with 1")
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="bench-sweep-"))
    try:
        print(f"cores: {os.cpu_count()}, load average before: {load()}")
        smoke, _ = timed_sweep(build_spec(load_preset("smoke")), folder, "smoke", workers=args.workers)
        print(f"smoke preset (8 runs, {args.workers} workers, pool start-up included): {smoke:.2f} s")
        spec = sample_spec()
        one, _ = timed_sweep(spec, folder, "one", workers=1)
        many, size = timed_sweep(spec, folder, "many", workers=args.workers)
        speedup = one / many
        verdict = "meets" if speedup >= TARGET_SPEEDUP else "MISSES"
        limit = ceiling(args.workers)
        print(f"paper sample (20 runs): 1 worker {one:.1f} s, {args.workers} workers {many:.1f} s, "
              f"speed-up {speedup:.2f}x ({verdict} the {TARGET_SPEEDUP}x target); database {size / 1e6:.0f} MB")
        print(f"machine ceiling now: {args.workers} independent busy loops reach {limit:.2f}x; "
              f"the sweep reached {speedup / limit:.0%} of it")
        print(f"projected full paper preset (150 runs): {one * 150 / 20 / 60:.1f} min with 1 worker, "
              f"{many * 150 / 20 / 60:.1f} min with {args.workers}; database ~{size * 150 / 20 / 1e6:.0f} MB")
        print(f"load average after: {load()}")
        if args.transports:
            transports(folder)
        if args.full:
            wall, size = timed_sweep(build_spec(load_preset("paper")), folder, "paper", workers=args.workers)
            print(f"\nfull paper preset (150 runs, {args.workers} workers): {wall / 60:.1f} min, "
                  f"database {size / 1e6:.0f} MB; load average {load()}")
    finally:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
