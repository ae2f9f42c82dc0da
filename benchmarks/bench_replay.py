"""Replay benchmark: is getting a full trace later as cheap as having stored it?

Prints, for issue 13's target (replay of one 1000-iteration run at least as fast as the original run with
its trace stored):

1. the wall time of the original run stored at ``--trace full``, as ``truss-des run`` stores it (the
   background writer process, ``open_store(..., background=True)``), store opened and closed included;
2. the wall time of ``truss-des replay`` of all its iterations (:func:`truss_des.replay.replay_run`: read
   and check the stored run, simulate it again checking every iteration, write the fired rules, the
   iteration, deadlock and wait rows in one transaction) into a copy of the same run stored at
   ``--trace iterations``;
3. their ratio (target: replay / original <= 1), and the CPU seconds of this process in each (the
   original run's writer process works on another core; the replay is one process).

The two are interleaved in each repetition so that both see the same machine; the best of ``--repeat``
of each is reported, and the ratio of each repetition's pair with their median (on a loaded machine the
pairs say more than the bests). The replayed file is checked to hold exactly the full file's fired rules.

Run: ``python benchmarks/bench_replay.py`` (``--repeat K``; ``--set FIELD=VALUE`` changes the run, default
method e, 7 HOSVs, seed 3: 1000 iterations, some 286 000 fired rules).
"""

from __future__ import annotations

import argparse
import shutil
import sqlite3
import statistics
import tempfile
import time
from pathlib import Path

from truss_des.config import load_config
from truss_des.db.store import open_store
from truss_des.replay import replay_run
from truss_des.runner import execute


def timed(action) -> tuple[float, float, object]:
    wall, cpu = time.perf_counter(), time.process_time()
    result = action()
    return time.perf_counter() - wall, time.process_time() - cpu, result


def store_run(config, path: Path, trace: str):
    with open_store(path, background=True, trace=trace) as store:
        return execute(config, store)


def fired_rows(path: Path) -> list[tuple]:
    connection = sqlite3.connect(path)
    try:
        return connection.execute("SELECT * FROM fired_rules ORDER BY run_id, iteration, hosv, order_i").fetchall()
    finally:
        connection.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=3, help="timed repetitions; the best is reported")
    parser.add_argument("--set", dest="sets", action="append", default=[], help="configuration field=value")
    args = parser.parse_args()
    config = load_config(None, {"learning.method": "e", "hosv": 7, "seed": 3}, args.sets)
    originals, replays = [], []
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        store_run(config, folder / "iterations.db", "iterations")
        for k in range(args.repeat):
            full = folder / f"full-{k}.db"
            wall, cpu, result = timed(lambda: store_run(config, full, "full"))
            originals.append((wall, cpu))
            copy = folder / f"replayed-{k}.db"
            shutil.copyfile(folder / "iterations.db", copy)
            wall, cpu, replayed = timed(lambda: replay_run(copy, 1))
            replays.append((wall, cpu))
            print(f"repetition {k + 1}: original run stored in full {originals[-1][0]:.2f} s, "
                  f"replay {replays[-1][0]:.2f} s", flush=True)
            if k == 0:
                assert fired_rows(copy) == fired_rows(full), "the replayed trace differs from the stored one"
                rows, iterations = replayed.fired_rows, result.summary.iterations
    (ow, oc), (rw, rc) = min(originals), min(replays)
    print(f"\nrun: method {config.learning.method}, {config.hosv} HOSVs, seed {config.seed}: {iterations} iterations, "
          f"{rows} fired rules (replayed rows checked equal to the stored ones)")
    print(f"original run, stored at --trace full (background writer): {ow:6.2f} s wall, {oc:6.2f} s CPU in this process")
    print(f"replay of all its iterations into an --trace iterations copy: {rw:6.2f} s wall, {rc:6.2f} s CPU")
    ratios = sorted(r[0] / o[0] for o, r in zip(originals, replays))
    print(f"replay / original: {rw / ow:.2f} best against best (target <= 1.00); per repetition "
          f"{', '.join(f'{x:.2f}' for x in ratios)}, median {statistics.median(ratios):.2f}; {args.repeat} repetitions")


if __name__ == "__main__":
    main()
