"""Interruptions: SIGKILL at random moments loses nothing (the soak script), SIGINT/SIGTERM stop cleanly.

``benchmarks/soak_sweep.py`` kills a real ``truss-des sweep`` with SIGKILL 25 times and resumes it;
its figures must all be zero. ``truss-des run`` and ``truss-des sweep`` stopped with SIGINT or SIGTERM
must exit 130, print no traceback, and leave an ``interrupted`` row whose iteration count matches the
iterations stored, in a database that passes ``PRAGMA integrity_check`` — whether the signal goes to the
command's process alone, to its whole process group (``kill -TERM -<pgid>``, Ctrl-C in a terminal), or to
every one of its processes, its background writer included (``pkill``, systemd stopping a cgroup).
"""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
from proc_support import alive, children, in_group

ROOT = Path(__file__).resolve().parents[1]
EXE = str(Path(sys.executable).with_name("truss-des"))
ENDLESS = ["--set", "convergence.max_iterations=1000000", "--quiet"]


def test_soak_25_sigkills_lose_duplicate_and_half_write_nothing(tmp_path):
    """25 SIGKILLs of a real sweep at random moments, each followed by a resume: no run lost, duplicated
    or half-written, integrity_check ok every time, results identical to an uninterrupted sweep."""
    done = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "soak_sweep.py"), "--kills", "25",
                           "--dir", str(tmp_path), "--json"], capture_output=True, text=True, timeout=400)
    assert done.returncode == 0, done.stdout + done.stderr
    figures = json.loads(done.stdout.strip().splitlines()[-1])
    assert figures["kills"] + figures["finished_before_kill"] == 25 and figures["kills_with_runs_left"] >= 15
    for name in ("runs_lost", "duplicated", "half_written", "integrity_failures", "results_differ", "extra_runs",
                 "orphans"):
        assert figures[name] == 0, (name, figures)


def _rows(db: Path) -> list[tuple]:
    with sqlite3.connect(db) as connection:
        assert connection.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        return connection.execute("SELECT status, iterations, (SELECT count(*) FROM iterations i "
                                  "WHERE i.run_id = runs.id) FROM runs ORDER BY id").fetchall()


def _stored_iterations(db: Path) -> int:
    if not db.exists():
        return 0
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5) as connection:
            return connection.execute("SELECT count(*) FROM iterations").fetchone()[0]
    except sqlite3.OperationalError:
        return 0


def _start_and_stop(command: list[str], db: Path, sig: int) -> subprocess.CompletedProcess:
    """Start ``command``, wait until it has stored some iterations, send ``sig``, collect it."""
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while _stored_iterations(db) == 0 and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)
    assert process.poll() is None, "finished before it could be interrupted"
    process.send_signal(sig)
    out, err = process.communicate(timeout=60)
    return subprocess.CompletedProcess(command, process.returncode, out, err)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_run_stops_cleanly_with_130_and_an_interrupted_run(tmp_path, sig):
    """`truss-des run` stopped by SIGINT or SIGTERM exits 130 without a traceback; its run is stored
    'interrupted' with exactly the iterations it stored."""
    db = tmp_path / "run.db"
    done = _start_and_stop([EXE, "run", "--db", str(db), *ENDLESS], db, sig)
    assert done.returncode == 130, done.stderr
    assert "Traceback" not in done.stderr and "interrupted" in done.stderr
    [(status, iterations, stored)] = _rows(db)
    assert status == "interrupted" and iterations == stored > 0
    said = " ".join(done.stderr.split())  # what was stored, and how to go on (issue 16)
    assert f"run 1 is stored in {db} with status 'interrupted'" in said and "run the same command again" in said


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_sweep_stops_cleanly_with_130_and_interrupted_runs(tmp_path, sig):
    """`truss-des sweep` stopped by SIGINT or SIGTERM exits 130 without a traceback; the runs its two
    workers were computing are stored 'interrupted', none is left 'running', and nothing else is stored."""
    db = tmp_path / "sweep.db"
    command = [EXE, "sweep", "--methods", "e", "--hosv", "5", "--seeds", "3", "--workers", "2", "--db", str(db),
               *ENDLESS]
    scratch = tmp_path / "tmp"  # where the sweep keeps its workers' run files
    scratch.mkdir()
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env=os.environ | {"TMPDIR": str(scratch)})
    deadline = time.monotonic() + 60  # until both workers are inside their (endless) runs, storing
    while process.poll() is None and time.monotonic() < deadline:
        files = list(scratch.glob("truss-des-sweep-*/run-*.db"))
        if len(files) == 2 and all(_stored_iterations(f) > 0 for f in files):
            break
        time.sleep(0.05)
    assert process.poll() is None, process.communicate()
    assert len(list(scratch.glob("truss-des-sweep-*/run-*.db"))) == 2, "the workers stored nothing within 60 s"
    process.send_signal(sig)
    out, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err
    assert "run the same command again to resume" in " ".join(err.split())
    rows = _rows(db)
    assert rows and {status for status, _, _ in rows} == {"interrupted"}, rows
    assert len(rows) <= 2
    for _, iterations, stored in rows:
        assert iterations == stored, rows


def _start_storing_run(db: Path) -> subprocess.Popen:
    """A `truss-des run` in a session (and process group) of its own, once its writer process has
    committed at least two batches of iterations (polled, so the signal lands in the steady state)."""
    process = subprocess.Popen([EXE, "run", "--db", str(db), *ENDLESS], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 60
    first = 0
    while process.poll() is None and time.monotonic() < deadline:
        stored = _stored_iterations(db)
        if first == 0:
            first = stored
        elif stored > first:
            break
        time.sleep(0.02)
    assert process.poll() is None, process.communicate()
    assert _stored_iterations(db) > first > 0, "no iterations stored within 60 s"
    return process


def _assert_stopped_cleanly(process: subprocess.Popen, db: Path, writers: list[int]) -> None:
    """Exit 130, no traceback, 'interrupted' with iterations = the rows stored, every stored iteration
    whole and numbered 1..n, and neither the writer nor anything else of the process group left."""
    out, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err and "error" not in err, err
    with sqlite3.connect(db) as connection:
        assert connection.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert connection.execute(
            "SELECT count(*) FROM iterations i WHERE i.fired_count != (SELECT count(*) FROM fired_rules f "
            "WHERE f.run_id = i.run_id AND f.iteration = i.number)").fetchone()[0] == 0, "a half-stored iteration"
        numbers = [n for (n,) in connection.execute("SELECT number FROM iterations ORDER BY number")]
    assert numbers == list(range(1, len(numbers) + 1)) and numbers
    [(status, iterations, stored)] = _rows(db)
    assert status == "interrupted" and iterations == stored == len(numbers)
    deadline = time.monotonic() + 5
    while (in_group(process.pid) or any(alive(pid) for pid in writers)) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not in_group(process.pid) and not [pid for pid in writers if alive(pid)], "processes left behind"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_run_stopped_by_a_signal_to_its_process_group_exits_130_with_every_iteration_stored(tmp_path, sig):
    """`kill -TERM -<pgid>` / `kill -INT -<pgid>` (what Ctrl-C in a terminal does) of a storing `truss-des
    run` behaves like the signal to the main process alone: the writer process keeps committing until the
    main process stops it, exit 130, the run 'interrupted' with exactly the stored iterations, none cut."""
    db = tmp_path / "group.db"
    process = _start_storing_run(db)
    writers = children(process.pid)
    assert len(writers) == 1, writers
    os.killpg(process.pid, sig)
    _assert_stopped_cleanly(process, db, writers)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_run_stopped_by_a_signal_to_each_of_its_processes_exits_130_with_every_iteration_stored(tmp_path, sig):
    """The same signal sent to the writer process first and then to the main process (``pkill``, systemd
    stopping the cgroup, a batch scheduler ending the job): the writer ignores it and goes on committing,
    and the outcome is the same as above — not exit 3 with the writer's queued iterations lost."""
    db = tmp_path / "every.db"
    process = _start_storing_run(db)
    writers = children(process.pid)
    assert len(writers) == 1, writers
    for pid in writers:
        os.kill(pid, sig)
    before, deadline = _stored_iterations(db), time.monotonic() + 30
    while _stored_iterations(db) <= before and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)  # the writer survived the signal: it commits the next batch
    assert process.poll() is None and _stored_iterations(db) > before, process.communicate()
    os.kill(process.pid, sig)
    _assert_stopped_cleanly(process, db, writers)
