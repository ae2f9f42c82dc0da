"""Trace-level benchmark (issue 13): a whole preset sweep at each trace level against the same sweep storing
nothing, and the size of what each level stores.

    python benchmarks/bench_trace_levels.py                    # the paper preset (150 runs), 2 workers
    python benchmarks/bench_trace_levels.py --preset smoke     # a quick look
    python benchmarks/bench_trace_levels.py --levels full      # only some levels
    python benchmarks/bench_trace_levels.py --rounds 1         # each sweep once (half the time, more noise)
    python benchmarks/bench_trace_levels.py --side-by-side --levels iterations   # floor and level at once

The floor is the same runs in the same pool of worker processes, longest first as the sweep orders them,
each simulated by ``truss_des.runner.execute`` with no store at all: the simulation alone. Each level is
a real ``run_sweep`` into a fresh SQLite file (workers write private run files that the sweep process
merges, as ``truss-des sweep`` does).

This shared 2-core machine runs the same sweep 10-20% faster or slower from one few minutes to the next,
as much as the storage costs, so one floor measured before the levels says little. The sweeps are
therefore run in rounds, mirrored: the floor, then each level, then (second round) each level again in
reverse, then the floor again (ABBA), so a steady drift of the machine's speed cancels out (for an even
number of rounds; an odd one ends unmirrored);
a level's ratio is its total wall time over the floor's total. Every single sweep is printed too, with
the load average, the cores it actually got, its CPU time split between the workers and the sweep
process, and the machine's steal time; the summary gives each level's ratio by CPU time as well. A
sweep slower than its floor then shows whether its workers did more work or the machine was slower
(the same floor's workers have taken 416 s and 472 s of CPU here, minutes apart). Targets: ``full`` at
most 1.25x the floor and 0.8 GB, ``iterations`` at most 1.1x and 30 MB (the paper preset).

Mirrored rounds still leave a few minutes' fluctuation in every ratio (one round of ``iterations`` has
measured 1.04x and the next 1.24x here, and four rounds 0.99x, 1.09x, 1.02x, 1.10x): a level that costs
a few per cent needs ``--rounds 4`` or more. ``--side-by-side`` measures the other way round: the floor and a
level run *at the same time*, each sweep in a process of its own with its own ``--workers`` workers, so
both see the same machine, minute for minute; each gets about half of it. Its figure is the ratio of the
two sweeps' CPU time (workers and sweep process), the extra work a level does; their wall times are
printed too, but whichever finishes first leaves the other the whole machine for its last minutes, so
the wall ratio understates the difference.

Bytes per fired rule are the database file's size over its fired-rule rows (everything in the file
counted: runs, iterations, dictionaries, b-tree pages' free space).
"""

from __future__ import annotations

import argparse
import os
import queue
import resource
import shutil
import sqlite3
import tempfile
import time
import traceback
from pathlib import Path

from truss_des.runner import execute
from truss_des.sweep import build_spec, load_preset, run_sweep
from truss_des.sweep.executors import make_executor
from truss_des.sweep.sweep import longest_first
from truss_des.trace import TRACE_LEVELS

TARGETS = {"full": (1.25, 800e6), "iterations": (1.10, 30e6)}


class Clocks:
    """CPU seconds of this process (the sweep process) and of its finished children (the pool's workers,
    counted once the pool has joined them), and the machine's steal time: the seconds the host gave
    this machine's cores to somebody else (the 8th field of /proc/stat's cpu line; 0 where absent)."""

    def __init__(self) -> None:
        own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
        self.own = own.ru_utime + own.ru_stime
        self.workers = children.ru_utime + children.ru_stime
        self.steal = steal_seconds()

    def since(self, start: Clocks) -> tuple[float, float, float]:
        return self.own - start.own, self.workers - start.workers, self.steal - start.steal


def steal_seconds() -> float:
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK") if len(fields) > 8 else 0.0
    except (OSError, ValueError):
        return 0.0


def load() -> str:
    return " / ".join(f"{x:.1f}" for x in os.getloadavg())


def simulate_only(config) -> int:
    """One run with nothing stored (in a worker process): its fired-rule count."""
    return execute(config).fired_rules


def floor(spec, workers: int) -> tuple[float, tuple[float, float, float], int]:
    """Wall time, CPU times (Clocks.since) and fired rules of the sweep's runs simulated in the same pool,
    storing nothing."""
    from truss_des.sweep.grid import expand

    runs = longest_first(expand(spec))
    clocks, started = Clocks(), time.perf_counter()
    with make_executor("process", workers) as pool:
        fired = sum(result for _, result in pool.map(simulate_only, [run.config for run in runs]))
    return time.perf_counter() - started, Clocks().since(clocks), fired


def stored(spec, workers: int, db: Path) -> tuple[float, tuple[float, float, float], int]:
    clocks, started = Clocks(), time.perf_counter()
    report = run_sweep(spec, str(db), workers=workers)
    wall = time.perf_counter() - started
    cpu = Clocks().since(clocks)
    assert not report.failed, [o.error for o in report.failed]
    with sqlite3.connect(db) as connection:
        fired = connection.execute("SELECT COALESCE(SUM(fired_count), 0) FROM iterations").fetchone()[0]
    return wall, cpu, fired


def measure(what: str, preset: str, workers: int, db: Path) -> tuple[float, tuple[float, float, float], int]:
    """One sweep of ``preset``: the floor (``what`` = "floor") or the level ``what`` stored into ``db``; its
    wall time, CPU times (Clocks.since) and fired rules."""
    if what == "floor":
        return floor(build_spec(load_preset(preset)), workers)
    return stored(build_spec(load_preset(preset), trace=what), workers, db)


def clocks_shown(wall: float, cpu: tuple[float, float, float]) -> str:
    own, workers, steal = cpu
    return (f"({(own + workers) / wall:.2f} cores used: workers {workers:6.1f} s CPU, sweep process {own:5.1f} s; "
            f"stolen {steal:5.1f} s)")


def _sweep_in_child(what: str, preset: str, workers: int, db: str, results) -> None:
    """One sweep of a side-by-side pair, in a process of its own: its wall time and Clocks back to ``results``,
    or its traceback (wall None) when it fails, so the parent never waits for a result that cannot come."""
    try:
        wall, cpu, _ = measure(what, preset, workers, Path(db))
    except BaseException:  # noqa: BLE001 - reported to the parent, which stops the other sweep
        results.put((what, None, traceback.format_exc()))
        raise SystemExit(1) from None  # the parent prints the traceback
    results.put((what, wall, cpu))


def _result(results, children) -> tuple:
    """The next child's result; a child that died without one (killed, out of memory) ends the benchmark."""
    while True:
        try:
            return results.get(timeout=1.0)
        except queue.Empty:
            dead = [child for child in children if child.exitcode not in (None, 0)]
            if dead:
                return (None, None, f"a side-by-side sweep died (exit {dead[0].exitcode}) without a result")


def side_by_side(args, levels: list[str], folder: Path) -> None:
    """For each level, ``args.rounds`` times: the floor and the level's sweep at once (see the docstring)."""
    import multiprocessing

    context = multiprocessing.get_context("spawn")
    print(f"preset {args.preset}, side by side: the floor and each level at once, {args.workers} workers each, "
          f"{args.rounds} round(s); load average before: {load()}")
    for level in levels:
        walls: dict[str, float] = {"floor": 0.0, level: 0.0}
        cpus: dict[str, float] = {"floor": 0.0, level: 0.0}
        for k in range(args.rounds):
            results = context.Queue()
            db = str(folder / f"{level}-side-{k}.db")
            children = [context.Process(target=_sweep_in_child, args=(what, args.preset, args.workers, db, results))
                        for what in ("floor", level)]
            for child in children:
                child.start()
            for _ in children:
                what, wall, cpu = _result(results, children)
                if wall is None:  # cpu is the failure: stop the other sweep rather than wait minutes for it
                    for child in children:
                        if child.is_alive():
                            child.terminate()
                        child.join()
                    raise SystemExit(f"the side-by-side sweep {what or ''} failed:\n{cpu}")
                walls[what] += wall
                cpus[what] += sum(cpu[:2])
                shown = "nothing stored" if what == "floor" else f"--trace {what}"
                print(f"  round {k + 1} {shown:18s}: {wall:7.1f} s wall  {clocks_shown(wall, cpu)}", flush=True)
            for child in children:
                child.join()
        size = Path(db).stat().st_size
        print(f"--trace {level}: {cpus[level] / cpus['floor']:.3f}x the floor's CPU time, "
              f"{walls[level] / walls['floor']:.3f}x its wall time (an understatement: see the docstring), "
              f"{size / 1e6:.1f} MB; over {args.rounds} round(s) side by side")


def mirrored_rounds(args, levels: list[str], folder: Path) -> None:
    """The floor and every level, ``args.rounds`` mirrored rounds (see the docstring)."""
    print(f"preset {args.preset}, {args.workers} workers, {args.rounds} round(s); load average before: {load()}")
    order = ["floor", *levels]
    schedule = [what for k in range(args.rounds) for what in (order if k % 2 == 0 else order[::-1])]
    walls: dict[str, list[float]] = {what: [] for what in order}
    cpus: dict[str, list[float]] = {what: [] for what in order}  # sweep process + workers
    sizes: dict[str, tuple[int, int]] = {}
    for k, what in enumerate(schedule):
        db = folder / f"{what}-{k}.db"
        wall, cpu, fired = measure(what, args.preset, args.workers, db)
        if what == "floor":
            print(f"{'nothing stored':15s}: {wall:7.1f} s wall  {clocks_shown(wall, cpu)}  "
                  f"{fired:,} fired rules  [load {load()}]", flush=True)
        else:
            sizes[what] = (db.stat().st_size, fired)
            keep = folder / f"{what}.db"
            db.replace(keep)
            print(f"{'--trace ' + what:15s}: {wall:7.1f} s wall  {clocks_shown(wall, cpu)}  "
                  f"{sizes[what][0] / 1e6:8.1f} MB  [load {load()}]", flush=True)
        walls[what].append(wall)
        cpus[what].append(sum(cpu[:2]))
    base = sum(walls["floor"])
    print(f"\nover {args.rounds} round(s): nothing stored {base / args.rounds:.1f} s a sweep on average")
    for level in levels:
        size, rows = sizes[level]
        ratio = sum(walls[level]) / base
        each = ", ".join(f"{w / f:.2f}x" for w, f in zip(walls[level], walls["floor"]))
        line = (f"{'--trace ' + level:15s}: {sum(walls[level]) / args.rounds:7.1f} s a sweep  {ratio:5.2f}x the floor "
                f"(round by round: {each}; by CPU time {sum(cpus[level]) / sum(cpus['floor']):.2f}x)  "
                f"{size / 1e6:8.1f} MB")
        if level == "full":
            line += f"  {size / max(rows, 1):5.1f} bytes per fired rule ({rows:,} rows)"
        target = TARGETS.get(level)
        if target is not None and args.preset == "paper":
            ok = ratio <= target[0] and size <= target[1]
            line += f"  [target <= {target[0]}x, <= {target[1] / 1e6:.0f} MB: {'ok' if ok else 'MISSED'}]"
        print(line)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--levels", default="full,iterations", help=f"comma-separated, of {', '.join(TRACE_LEVELS)}")
    parser.add_argument("--rounds", type=int, default=2,
                        help="mirrored rounds of all sweeps (floor, levels, then levels reversed, floor); with "
                             "--side-by-side, pairs (the floor and the level at once) per level; default 2")
    parser.add_argument("--side-by-side", action="store_true",
                        help="run the floor and each level at the same time and compare their CPU time")
    parser.add_argument("--keep", type=Path, help="keep the databases in this directory")
    args = parser.parse_args()
    if args.rounds < 1:
        parser.error(f"--rounds must be at least 1, got {args.rounds}")
    levels = [level for level in args.levels.split(",") if level]
    unknown = [level for level in levels if level not in TRACE_LEVELS]
    if unknown or not levels:
        parser.error(f"--levels: unknown level(s) {', '.join(unknown) or '(none given)'}; "
                     f"choose from {', '.join(TRACE_LEVELS)}")
    folder = Path(tempfile.mkdtemp(prefix="bench-trace-levels-"))
    try:
        if args.side_by_side:
            side_by_side(args, levels, folder)
        else:
            mirrored_rounds(args, levels, folder)
        if args.keep:
            args.keep.mkdir(parents=True, exist_ok=True)
            for db in folder.glob("*.db"):
                shutil.copy(db, args.keep / db.name)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
