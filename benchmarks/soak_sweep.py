"""Soak test of resumable sweeps: kill a real ``truss-des sweep`` with SIGKILL at random moments, resume.

    python benchmarks/soak_sweep.py                 # 25 kills (what the test suite runs)
    python benchmarks/soak_sweep.py --kills 200     # a manual overnight-style soak

The same sweep command is started again and again, each time killed with SIGKILL: every other time
after a random delay (uniform in ``--min-delay``..``--max-delay`` seconds: start-up, planning, the first
runs), and in between within half a second after the sweep stored its next run (computing and merging). After every kill the database must pass ``PRAGMA integrity_check`` and hold no duplicated,
lost or half-written run: a run ``complete`` without all its iterations, an iteration without all its
fired rules, or a deadlock iteration without its deadlock record. After the last kill the command runs to
the end, and every stored run (summary and full trace) must equal an uninterrupted sweep of the same grid.

Prints one line per figure and, with ``--json``, a JSON object; exits 1 if any figure is not zero/ok.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import random
import shutil
import signal
import sqlite3
import subprocess
import sys
import tempfile
import time
from pathlib import Path

EXE = str(Path(sys.executable).with_name("truss-des"))
GRID = ('name = "soak"\nseeds = 4\n[convergence]\nmax_iterations = {iterations}\n'
        '[grid]\n"learning.method" = ["c", "e"]\nhosv = [3, 4, 5, 6]\n')
SUMMARY = ("run_key", "status", "config_fingerprint", "converged", "iterations", "convergence_iteration",
           "learned_steps", "best_steps", "completed_iterations", "deadlocks", "step_caps")
TRACE_TABLES = ("iterations", "fired_rules", "deadlocks", "deadlock_waits", "rules")


def sweep_command(config: Path, db: Path, workers: int) -> list[str]:
    return [EXE, "sweep", "--config", str(config), "--db", str(db), "--workers", str(workers), "--quiet"]


def connect(db: Path) -> sqlite3.Connection:
    return sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30)


def has_schema(db: Path) -> bool:
    if not db.exists():
        return False
    with connect(db) as connection:
        return connection.execute("SELECT count(*) FROM sqlite_master WHERE name = 'runs'").fetchone()[0] == 1


def check(db: Path) -> dict[str, int | bool]:
    """Integrity and consistency of the database right after a kill."""
    if not has_schema(db):
        return {"integrity_ok": True, "duplicated": 0, "half_written": 0, "complete": 0}
    with connect(db) as connection:
        q = lambda sql: connection.execute(sql).fetchone()[0]  # noqa: E731 - local shorthand
        integrity = connection.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        foreign = not connection.execute("PRAGMA foreign_key_check").fetchall()
        duplicated = q("SELECT coalesce(sum(n - 1), 0) FROM (SELECT count(*) AS n FROM runs "
                       "WHERE run_key IS NOT NULL GROUP BY run_key)")
        half = q("SELECT count(*) FROM runs r WHERE r.status = 'complete' AND "
                 "r.iterations != (SELECT count(*) FROM iterations i WHERE i.run_id = r.id)")
        half += q("SELECT count(*) FROM iterations i WHERE i.fired_count != (SELECT count(*) FROM fired_rules f "
                  "WHERE f.run_id = i.run_id AND f.iteration = i.number)")
        half += q("SELECT count(*) FROM iterations i WHERE i.outcome = 'deadlock' AND NOT EXISTS "
                  "(SELECT 1 FROM deadlocks d WHERE d.run_id = i.run_id AND d.iteration = i.number)")
        half += q("SELECT count(*) FROM runs r WHERE r.status = 'complete' AND NOT EXISTS "
                  "(SELECT 1 FROM rules s WHERE s.run_id = r.id)")
        complete = q("SELECT count(*) FROM runs WHERE status = 'complete'")
    return {"integrity_ok": integrity and foreign, "duplicated": duplicated, "half_written": half,
            "complete": complete}


def results(db: Path) -> dict[str, tuple]:
    """Per run key: its summary columns and a digest of every row of its trace (run ids left out)."""
    with connect(db) as connection:
        out: dict[str, tuple] = {}
        for row in connection.execute(f"SELECT id, {', '.join(SUMMARY)} FROM runs WHERE run_key IS NOT NULL"):
            digests = []
            for table in TRACE_TABLES:
                cursor = connection.execute(f"SELECT * FROM {table} WHERE run_id = ? ORDER BY 1, 2, 3", (row[0],))
                keep = [i for i, d in enumerate(cursor.description) if d[0] not in ("run_id", "id")]
                digest = hashlib.sha256(repr([tuple(r[i] for i in keep) for r in cursor]).encode()).hexdigest()
                digests.append(digest)
            out[row[1]] = (*row[1:], *digests)
    return out


def descendants(pid: int) -> list[int]:
    """Processes whose parent is ``pid`` (the sweep's workers), from /proc (Linux)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            if int(stat.read_text().rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(stat.parent.name))
        except (OSError, IndexError, ValueError):
            continue
    return found


def orphans(pids: list[int], within: float = 15.0) -> int:
    """How many of ``pids`` are still alive (not zombies) ``within`` seconds after their sweep died."""
    def alive(pid: int) -> bool:
        try:
            return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
        except OSError:
            return False
    stop = time.monotonic() + within
    while any(alive(pid) for pid in pids) and time.monotonic() < stop:
        time.sleep(0.05)
    left = [pid for pid in pids if alive(pid)]
    for pid in left:  # say which, so a failure can be diagnosed
        try:
            command = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            command = "?"
        print(f"orphan {pid}: {command[:200]}", file=sys.stderr)
        print(where(pid), file=sys.stderr)
    return len(left)


def where(pid: int) -> str:
    """Where a live process is stuck, for the failure message: each thread's state, kernel wait channel and
    signal masks (from /proc), and its Python stacks when ``py-spy`` is installed."""
    lines = []
    for task in sorted(Path(f"/proc/{pid}/task").glob("[0-9]*")):
        try:
            status = dict(line.split(":", 1) for line in (task / "status").read_text().splitlines() if ":" in line)
            fields = " ".join(f"{k}={status[k].strip()}" for k in ("State", "SigPnd", "ShdPnd", "SigBlk", "SigCgt")
                              if k in status)
            lines.append(f"  thread {task.name}: {fields} wchan={(task / 'wchan').read_text()}")
        except OSError:
            continue
    spy = shutil.which("py-spy")
    if spy:
        try:
            done = subprocess.run([spy, "dump", "--pid", str(pid)], capture_output=True, text=True, timeout=20)
            lines.append(done.stdout + done.stderr)
        except (OSError, subprocess.SubprocessError) as exc:
            lines.append(f"  py-spy: {exc}")
    return "\n".join(lines)


def wait_for_progress(db: Path, complete: int, process: subprocess.Popen, deadline: float) -> None:
    """Return once ``db`` holds more than ``complete`` complete runs (or the sweep ended, or the deadline)."""
    while process.poll() is None and time.monotonic() < deadline:
        try:
            if check_complete(db) > complete:
                return
        except sqlite3.Error:
            pass
        time.sleep(0.02)


def check_complete(db: Path) -> int:
    if not has_schema(db):
        return 0
    with connect(db) as connection:
        return connection.execute("SELECT count(*) FROM runs WHERE status = 'complete'").fetchone()[0]


def soak(kills: int, workers: int, seed: int, min_delay: float, max_delay: float, iterations: int,
         folder: Path) -> dict[str, object]:
    config = folder / "soak.toml"
    config.write_text(GRID.format(iterations=iterations))
    reference = folder / "reference.db"
    started = time.monotonic()
    done = subprocess.run(sweep_command(config, reference, workers), capture_output=True, text=True, timeout=600)
    if done.returncode != 0:
        raise SystemExit(f"the uninterrupted sweep failed: {done.stderr}")
    # Kill moments scale with how long the whole sweep takes here, so a fast (quiet) machine is not
    # done before the kills land, and a slow one still gets kills late in the sweep.
    max_delay = max(min_delay + 0.1, min(max_delay, 0.9 * (time.monotonic() - started)))
    expected = results(reference)
    rng = random.Random(seed)
    figures: dict[str, object] = {"kills": 0, "kills_with_runs_left": 0, "finished_before_kill": 0, "orphans": 0,
                                  "integrity_failures": 0,
                                  "duplicated": 0, "half_written": 0, "runs_lost": 0, "results_differ": 0,
                                  "extra_runs": 0, "runs": len(expected), "cycles": 1}
    progress = []
    db = folder / "soak-1.db"
    for attempt in range(kills):
        before = check_complete(db)
        if before == len(expected):  # this database is complete: check it, and soak a fresh one
            _tally(figures, db, expected)
            figures["cycles"] += 1
            db = folder / f"soak-{figures['cycles']}.db"
            before = 0
        process = subprocess.Popen(sweep_command(config, db, workers), stdout=subprocess.DEVNULL,
                                   stderr=subprocess.DEVNULL)
        if attempt % 2 and before < len(expected):
            # every other kill lands just after the sweep stored its next run: inside computing and merging
            wait_for_progress(db, before, process, deadline=time.monotonic() + 60)
            time.sleep(rng.uniform(0.0, 0.5))
        else:  # at a random moment from the start: start-up, planning, the first runs
            time.sleep(rng.uniform(min_delay, max_delay))
        workers_then = descendants(process.pid)
        if process.poll() is None:
            process.send_signal(signal.SIGKILL)
            figures["kills"] += 1
            figures["kills_with_runs_left"] += before < len(expected)
        else:
            figures["finished_before_kill"] += 1
        process.wait(timeout=60)
        figures["orphans"] += orphans(workers_then)
        state = check(db)
        figures["integrity_failures"] += not state["integrity_ok"]
        figures["duplicated"] += state["duplicated"]
        figures["half_written"] += state["half_written"]
        progress.append(state["complete"])
    final = subprocess.run(sweep_command(config, db, workers), capture_output=True, text=True, timeout=600)
    if final.returncode != 0:
        raise SystemExit(f"the resumed sweep failed: {final.stderr}")
    _tally(figures, db, expected)
    figures["complete_after_each_kill"] = progress
    return figures


def _tally(figures: dict[str, object], db: Path, expected: dict[str, tuple]) -> None:
    """Add one finished (resumed) database's defects to the figures."""
    state = check(db)
    figures["integrity_failures"] += not state["integrity_ok"]
    figures["duplicated"] += state["duplicated"]
    figures["half_written"] += state["half_written"]
    got = results(db)
    figures["runs_lost"] += len(expected.keys() - got.keys())
    figures["results_differ"] += sum(got.get(key) != value for key, value in expected.items() if key in got)
    figures["extra_runs"] += len(got.keys() - expected.keys())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--kills", type=int, default=25, help="SIGKILLs to deliver (default 25, as in CI)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0, help="seed of the random kill moments")
    parser.add_argument("--min-delay", type=float, default=0.3, help="shortest time before a kill, s")
    parser.add_argument("--max-delay", type=float, default=4.0, help="longest time before a kill, s")
    parser.add_argument("--iterations", type=int, default=30, help="iteration budget of each of the 32 runs")
    parser.add_argument("--dir", type=Path, default=None, help="keep the databases here (default: a temp dir)")
    parser.add_argument("--json", action="store_true", help="also print the figures as one JSON object")
    args = parser.parse_args(argv)
    started = time.perf_counter()
    if args.dir is not None:
        args.dir.mkdir(parents=True, exist_ok=True)
        figures = soak(args.kills, args.workers, args.seed, args.min_delay, args.max_delay, args.iterations, args.dir)
    else:
        with tempfile.TemporaryDirectory(prefix="truss-des-soak-") as folder:
            figures = soak(args.kills, args.workers, args.seed, args.min_delay, args.max_delay, args.iterations,
                           Path(folder))
    figures["wall_time_s"] = round(time.perf_counter() - started, 1)
    ok = all(figures[k] == 0 for k in ("orphans", "integrity_failures", "duplicated", "half_written", "runs_lost",
                                         "results_differ", "extra_runs"))
    print(f"SIGKILLs delivered        {figures['kills']} ({figures['kills_with_runs_left']} while runs were left to "
          f"compute; the sweep finished first {figures['finished_before_kill']} times)")
    print(f"runs in the sweep         {figures['runs']} (soaked {figures['cycles']} times from an empty database)")
    print(f"orphaned worker processes {figures['orphans']} (alive 15 s after their sweep was killed)")
    print(f"runs lost                 {figures['runs_lost']}")
    print(f"runs duplicated           {figures['duplicated']}")
    print(f"half-written              {figures['half_written']}")
    print(f"integrity_check failures  {figures['integrity_failures']} (checked after every kill and at the end)")
    print(f"results differing from an uninterrupted sweep  {figures['results_differ']} (extra runs {figures['extra_runs']})")
    print(f"complete runs after each kill  {figures['complete_after_each_kill']}")
    print(f"wall time                 {figures['wall_time_s']} s  -> {'OK' if ok else 'FAILED'}")
    if args.json:
        print(json.dumps(figures))
    return 0 if ok else 1


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
