"""A disk that fills up while runs are being written (a 1 MiB tmpfs; root only).

The transaction in progress must be rolled back, the database must pass ``PRAGMA integrity_check``
with only whole iterations in it, the command must say the disk is full (exit 3, no traceback), and
once there is space again (the tmpfs remounted bigger) the same sweep must resume and end with every
run stored exactly as an uninterrupted sweep stores it. Mounting needs root: where it is impossible the
tests skip locally and FAIL under CI (``CI`` set), so CI cannot pass without exercising a full disk.
"""

from __future__ import annotations

import contextlib
import os
import sqlite3
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

EXE = str(Path(sys.executable).with_name("truss-des"))
SWEEP = ["--methods", "e", "--hosv", "5", "--seeds", "2", "--set", "convergence.max_iterations=150", "--quiet"]
RUN_SUMMARY = ("run_key", "status", "iterations", "converged", "convergence_iteration", "best_steps",
               "completed_iterations", "deadlocks")


@contextlib.contextmanager
def small_disk(folder: Path, size: str = "1m") -> Iterator[Path]:
    """A tmpfs of ``size`` mounted at ``folder``, unmounted afterwards."""
    folder.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        message = f"cannot mount a small tmpfs (needs root): {done.stderr.strip() or done.returncode}"
        if os.environ.get("CI"):
            pytest.fail(message)
        pytest.skip(message)
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], check=False)


def grow(folder: Path, size: str = "128m") -> None:
    subprocess.run(["mount", "-o", f"remount,size={size}", str(folder)], check=True)


def assert_whole(db: Path) -> None:
    """Integrity ok, foreign keys hold, every stored iteration has all its fired rules, and no run is
    'complete' without all its iterations."""
    with sqlite3.connect(db) as connection:
        assert connection.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert connection.execute("PRAGMA foreign_key_check").fetchall() == []
        assert connection.execute(
            "SELECT count(*) FROM iterations i WHERE i.fired_count != (SELECT count(*) FROM fired_rules f "
            "WHERE f.run_id = i.run_id AND f.iteration = i.number)").fetchone()[0] == 0
        assert connection.execute(
            "SELECT count(*) FROM runs r WHERE r.status = 'complete' AND r.iterations != "
            "(SELECT count(*) FROM iterations i WHERE i.run_id = r.id)").fetchone()[0] == 0


def assert_disk_full_message(done: subprocess.CompletedProcess) -> None:
    assert done.returncode == 3, done.stderr
    assert "Traceback" not in done.stderr
    assert "is full" in done.stderr and "rolled back" in done.stderr, done.stderr


def summaries(db: Path) -> dict[str, tuple]:
    with sqlite3.connect(db) as connection:
        rows = connection.execute(f"SELECT {', '.join(RUN_SUMMARY)} FROM runs WHERE run_key IS NOT NULL")
        return {row[0]: row for row in rows}


def test_run_on_a_full_disk_rolls_back_says_so_and_the_database_works_again_with_space(tmp_path):
    """`truss-des run` that fills the disk exits 3 saying the disk is full; the file is intact with whole
    iterations only; after the disk grows the same database takes a new run."""
    with small_disk(tmp_path / "disk") as disk:
        db = disk / "runs.db"
        done = subprocess.run([EXE, "run", "--db", str(db), "--set", "convergence.max_iterations=2000", "--quiet"],
                              capture_output=True, text=True, timeout=300)
        assert_disk_full_message(done)
        assert_whole(db)
        with sqlite3.connect(db) as connection:
            assert connection.execute("SELECT count(*) FROM runs WHERE status = 'complete'").fetchone()[0] == 0
        grow(disk)
        again = subprocess.run([EXE, "run", "--db", str(db), "--set", "convergence.max_iterations=50", "--quiet"],
                               capture_output=True, text=True, timeout=300)
        assert again.returncode == 0, again.stderr
        assert_whole(db)


def test_sweep_on_a_full_disk_rolls_back_then_resumes_identically_once_there_is_space(tmp_path):
    """A sweep that fills the disk exits 3 saying so, leaving an intact database; run again after the disk
    grows, it completes every run, each identical to the same sweep on an ample disk."""
    reference = tmp_path / "reference.db"
    done = subprocess.run([EXE, "sweep", "--db", str(reference), *SWEEP], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    with small_disk(tmp_path / "disk") as disk:
        db = disk / "sweep.db"
        full = subprocess.run([EXE, "sweep", "--db", str(db), *SWEEP], capture_output=True, text=True, timeout=300)
        assert_disk_full_message(full)
        assert_whole(db)
        grow(disk)
        resumed = subprocess.run([EXE, "sweep", "--db", str(db), *SWEEP], capture_output=True, text=True,
                                 timeout=300)
        assert resumed.returncode == 0, resumed.stderr
        assert_whole(db)
        got, expected = summaries(db), summaries(reference)
        assert got == expected and {row[1] for row in got.values()} == {"complete"}
