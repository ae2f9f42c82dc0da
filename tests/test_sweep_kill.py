"""A real sweep process killed with SIGKILL at several moments, then resumed; SIGINT/SIGTERM stop cleanly.

The sweep runs as ``.venv/bin/truss-des sweep`` in a subprocess with two worker processes, exactly as
a user runs it. After every kill the same command is run again; at the end every run must be stored
exactly once, complete, with results identical to an uninterrupted sweep, and SQLite must report the
file intact. SIGINT and SIGTERM are sent to the sweep process alone and to its whole process group (the
workers included, as Ctrl-C in a terminal does).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
from proc_support import alive, children, in_group
from sweep_support import assert_same_results, stored_runs

from truss_des.sweep import run_sweep
from truss_des.sweep.grid import build_spec

EXE = Path(sys.executable).with_name("truss-des")
SPEC = {"name": "kill", "seeds": 2, "convergence": {"max_iterations": 60},
        "grid": {"learning.method": ["c", "e"], "hosv": [3, 5, 6]}}  # 12 runs of a few tenths of a second each
TOML = ('name = "kill"\nseeds = 2\n[convergence]\nmax_iterations = 60\n'
        '[grid]\n"learning.method" = ["c", "e"]\nhosv = [3, 5, 6]\n')


def command(config: Path, db: Path) -> list[str]:
    return [str(EXE), "sweep", "--config", str(config), "--db", str(db), "--workers", "2", "--quiet"]


def complete_runs(db: Path) -> int:
    if not db.exists():
        return 0
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5) as connection:
            return connection.execute("SELECT count(*) FROM runs WHERE status = 'complete'").fetchone()[0]
    except sqlite3.OperationalError:  # schema not created yet
        return 0


def start_and_kill(config: Path, db: Path, after_complete: int, sig: int, deadline: float = 60) -> tuple[int, list[int]]:
    """Start the sweep, wait until ``after_complete`` runs are stored complete, send ``sig``.

    Returns the exit code and the pids of the sweep's child processes at the moment of the signal.
    """
    process = subprocess.Popen(command(config, db), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    stop = time.monotonic() + deadline
    while complete_runs(db) < after_complete and process.poll() is None and time.monotonic() < stop:
        time.sleep(0.02)
    workers = children(process.pid)
    if process.poll() is None:
        process.send_signal(sig)
    _, stderr = process.communicate(timeout=30)
    if process.returncode not in (130, -signal.SIGKILL):
        print(stderr.decode(errors="replace"))  # shown by pytest when the test fails
    return process.returncode, workers


def assert_counts_stored(db: Path) -> None:
    """Every run, complete or cut short, says how many iterations are stored for it."""
    with sqlite3.connect(db) as connection:
        counts = connection.execute("SELECT run_key, status, iterations, (SELECT count(*) FROM iterations i "
                                    "WHERE i.run_id = runs.id) FROM runs").fetchall()
    assert all(iterations == stored for _, _, iterations, stored in counts), counts


def assert_gone(pids: list[int], within: float = 15) -> None:
    stop = time.monotonic() + within
    while any(alive(pid) for pid in pids) and time.monotonic() < stop:
        time.sleep(0.05)
    assert not [pid for pid in pids if alive(pid)], "worker processes outlived the sweep"


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("reference") / "reference.db"
    run_sweep(build_spec(SPEC), str(path), executor="local")
    return path


def test_kill_9_at_several_points_then_resume_stores_every_run_once_and_identically(tmp_path, reference):
    config = tmp_path / "sweep.toml"
    config.write_text(TOML)
    db = tmp_path / "killed.db"
    cut_short = 0
    for after in (0, 1, 4, 8):  # before the first run is stored, then after 1, 4 and 8 of 12
        code, workers = start_and_kill(config, db, after, signal.SIGKILL)
        cut_short += code == -signal.SIGKILL and complete_runs(db) < 12
        assert_gone(workers)  # workers die with the sweep (stopping.die_with_parent)
        with sqlite3.connect(db) as connection:
            assert connection.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    assert cut_short >= 3, "the sweep finished before it could be killed: make its runs longer"
    done = subprocess.run(command(config, db), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "0 failed" in done.stdout and "reused" in done.stdout
    runs = stored_runs(db)  # raises if any key is stored twice
    assert len(runs) == 12 and {row["status"] for row in runs.values()} == {"complete"}
    assert_same_results(db, reference)
    with sqlite3.connect(db) as connection:
        assert connection.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert connection.execute("PRAGMA foreign_key_check").fetchall() == []


def test_sigint_then_sigterm_exit_130_and_the_same_command_then_completes_the_sweep(tmp_path, reference):
    config = tmp_path / "sweep.toml"
    config.write_text(TOML)
    db = tmp_path / "stopped.db"
    for sig, after in ((signal.SIGINT, 1), (signal.SIGTERM, 3)):
        code, workers = start_and_kill(config, db, after, sig)
        assert code == 130, f"{signal.Signals(sig).name}: exit {code}"
        assert_gone(workers)
        statuses = {row["status"] for row in stored_runs(db).values()}
        assert statuses <= {"complete", "interrupted"} and complete_runs(db) < 12
        assert_counts_stored(db)
    done = subprocess.run(command(config, db), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert_same_results(db, reference)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_signal_to_the_whole_process_group_exits_130_keeps_finished_runs_and_resumes(tmp_path, reference, sig):
    """`kill -INT/-TERM -<pgid>` of a sweep in a session of its own, once 2 of its 12 runs are stored:
    exit 130, those runs complete, the others at most 'interrupted' (with their stored count), no worker
    or other process of the group left; the same command then completes the sweep identically."""
    config = tmp_path / "sweep.toml"
    config.write_text(TOML)
    db = tmp_path / "group.db"
    process = subprocess.Popen(command(config, db), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                               start_new_session=True)
    deadline = time.monotonic() + 60
    while complete_runs(db) < 2 and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    workers = children(process.pid)
    assert process.poll() is None and complete_runs(db) < 12, "the sweep finished before it could be stopped"
    assert len(workers) >= 2, workers
    os.killpg(process.pid, sig)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr
    assert "Traceback" not in stderr and "interrupted" in stderr, stderr
    assert_gone(workers)
    assert_gone(in_group(process.pid))
    with sqlite3.connect(db) as connection:
        assert connection.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        stopped = connection.execute("SELECT status, iterations, (SELECT count(*) FROM iterations i "
                                     "WHERE i.run_id = runs.id) FROM runs").fetchall()
    assert {status for status, _, _ in stopped} <= {"complete", "interrupted"}, stopped
    assert 2 <= sum(status == "complete" for status, _, _ in stopped) < 12, stopped
    for status, iterations, stored in stopped:  # complete or cut short: the count is what is stored
        assert iterations == stored, stopped
    done = subprocess.run(command(config, db), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "0 failed" in done.stdout and "reused" in done.stdout
    runs = stored_runs(db)
    assert len(runs) == 12 and {row["status"] for row in runs.values()} == {"complete"}
    assert_same_results(db, reference)


SLOW_START = """import os, time
time.sleep(float(os.environ.get("TRUSS_DES_TEST_SLOW_START", "0")))
"""


def _signal_bits(pid: int, field: str) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1], 16)
    raise AssertionError(f"no {field} in /proc/{pid}/status")


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
def test_a_ctrl_c_landing_in_a_worker_still_starting_is_discarded_and_the_sweep_completes(tmp_path, reference):
    """Every Python the sweep starts sleeps 2 s as it starts (a ``sitecustomize`` on PYTHONPATH): a worker
    caught there — before its initializer ignores SIGINT — has SIGINT and SIGTERM blocked, and a SIGINT sent
    to it then is discarded: the worker starts, the sweep exits 0 with all 12 runs identical to the
    reference, and nothing printed a traceback (before, the worker died in multiprocessing's start-up)."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(SLOW_START)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(site), os.environ.get("PYTHONPATH")])),
           "TRUSS_DES_TEST_SLOW_START": "2"}
    config = tmp_path / "sweep.toml"
    config.write_text(TOML)
    db = tmp_path / "slow.db"
    process = subprocess.Popen(command(config, db), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env=env)
    deadline = time.monotonic() + 60
    worker = None
    while worker is None and process.poll() is None and time.monotonic() < deadline:
        for pid in children(process.pid):
            with contextlib.suppress(OSError):
                if b"spawn_main" in Path(f"/proc/{pid}/cmdline").read_bytes():
                    worker = pid
        time.sleep(0.01)
    assert worker is not None, "no worker process started"
    blocked = _signal_bits(worker, "SigBlk")  # still inside the 2 s sleep: its initializer has not run
    assert blocked & (1 << (signal.SIGINT - 1)) and blocked & (1 << (signal.SIGTERM - 1)), hex(blocked)
    os.kill(worker, signal.SIGINT)
    stdout, stderr = process.communicate(timeout=120)
    assert process.returncode == 0, stderr
    assert "Traceback" not in stderr and "0 failed" in stdout, stdout + stderr
    runs = stored_runs(db)
    assert len(runs) == 12 and {row["status"] for row in runs.values()} == {"complete"}
    assert_same_results(db, reference)


WORKER_CLOSES = """
import sys
from truss_des.db.engine import make_engine
from truss_des.sweep.worker import init_worker
from sqlalchemy.engine import make_url

init_worker()
engine = make_engine(make_url(sys.argv[1]))
for error in (KeyboardInterrupt, ValueError):
    def do_close(connection, error=error):
        connection.close()
        raise error("raised while closing")
    engine.dialect.do_close = do_close
    connection = engine.connect()
    try:
        connection.close()
    except BaseException as exc:
        print(type(exc).__name__, "propagated")
    else:
        print(error.__name__, "swallowed")
"""


def test_a_worker_does_not_log_its_stop_signal_landing_in_a_connection_close_as_an_error(tmp_path):
    """SIGTERM's KeyboardInterrupt inside SQLAlchemy's connection close (its pool logs any exception there
    with a traceback, and re-raises a KeyboardInterrupt) still stops the worker but prints nothing; a real
    error there is still logged."""
    done = subprocess.run([sys.executable, "-c", WORKER_CLOSES, f"sqlite:///{tmp_path / 'w.db'}"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    # SQLAlchemy re-raises what is not an Exception and only logs the rest
    assert done.stdout.split("\n")[:2] == ["KeyboardInterrupt propagated", "ValueError swallowed"], done.stdout
    assert "KeyboardInterrupt" not in done.stderr, done.stderr
    assert "Exception closing connection" in done.stderr and "ValueError: raised while closing" in done.stderr


def test_a_stop_signal_swallowed_by_a_weakref_callback_prints_nothing_but_real_errors_still_show(capfd,
                                                                                                 monkeypatch):
    """SIGTERM's KeyboardInterrupt can land in a weakref callback (SQLAlchemy's event registry), where Python
    swallows it and prints "Exception ignored ... Traceback"; a worker that is stopping prints nothing there
    (it raises again at the next iteration), while any other error in such a callback is still reported."""
    import weakref

    from truss_des.stopping import WorkerStopper

    stopper = WorkerStopper()  # a worker's, after its SIGTERM (not installed: this is pytest's process)
    stopper.request(signal.SIGTERM)
    monkeypatch.setattr(sys, "unraisablehook", stopper.unraisablehook)

    class Thing:
        pass

    def interrupted(_ref):
        raise KeyboardInterrupt

    def broken(_ref):
        raise ZeroDivisionError("a real error")

    thing = Thing()
    ref = weakref.ref(thing, interrupted)
    del thing
    assert ref() is None and capfd.readouterr().err == ""
    thing = Thing()
    ref = weakref.ref(thing, broken)
    del thing
    assert "ZeroDivisionError: a real error" in capfd.readouterr().err
