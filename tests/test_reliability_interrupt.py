"""Interruptions: SIGKILL at random moments loses nothing (the soak script), SIGINT/SIGTERM stop cleanly.

``benchmarks/soak_sweep.py`` kills a real ``truss-des sweep`` with SIGKILL 25 times and resumes it;
its figures must all be zero. ``truss-des run`` and ``truss-des sweep`` stopped with SIGINT or SIGTERM
must exit 130, print no traceback, and leave an ``interrupted`` row whose iteration count matches the
iterations stored, in a database that passes ``PRAGMA integrity_check``.
"""

from __future__ import annotations

import json
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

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


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_sweep_stops_cleanly_with_130_and_interrupted_runs(tmp_path, sig):
    """`truss-des sweep` stopped by SIGINT or SIGTERM exits 130 without a traceback; the runs its two
    workers were computing are stored 'interrupted', none is left 'running', and nothing else is stored."""
    db = tmp_path / "sweep.db"
    command = [EXE, "sweep", "--methods", "e", "--hosv", "5", "--seeds", "3", "--workers", "2", "--db", str(db),
               *ENDLESS]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(6)  # start-up, then a few seconds inside the (endless) runs
    assert process.poll() is None
    process.send_signal(sig)
    out, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err
    rows = _rows(db)
    assert rows and {status for status, _, _ in rows} == {"interrupted"}, rows
    assert len(rows) <= 2
    for _, iterations, stored in rows:
        assert iterations is None or iterations == stored
