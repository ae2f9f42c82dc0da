"""The stop object (:mod:`truss_des.stopping`): what each kind of process does with SIGINT and SIGTERM.

The end-to-end cases — real commands stopped by real signals — are in test_reliability_interrupt.py,
test_db_background.py and test_sweep_kill.py; these pin the object's own contract, each in a second or less.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from db_support import small_config
from proc_support import alive
from typer.testing import CliRunner

from truss_des.cli.main import app
from truss_des.runner import execute
from truss_des.stopping import StopSignalMask, Stopper, installed


def test_a_stopper_turns_sigterm_and_sigint_into_keyboardinterrupt_remembers_the_first_and_restores():
    before, outer = (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)), installed()
    with Stopper() as stop:
        assert installed() is stop and not stop.requested and stop.signal is None
        stop.raise_if_requested()  # nothing came: nothing raised
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(5)
        assert stop.requested and stop.signal == signal.SIGTERM
        with pytest.raises(KeyboardInterrupt):
            stop.raise_if_requested()
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before
    assert installed() is outer


@pytest.mark.parametrize("command", [["run", "--no-store"], ["sweep", "--executor", "local"]])
def test_a_command_called_in_process_leaves_the_signal_handlers_as_it_found_them(command, tmp_path):
    """The command's stopper is put back when it returns, so a later in-process run (a test, a notebook)
    finds neither its handlers nor its request."""
    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    result = CliRunner().invoke(app, [*command, "--quiet", "--db", str(tmp_path / "c.db"),
                                      "--set", "convergence.max_iterations=2"])
    assert result.exit_code == 0, result.output
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before


def test_a_stopper_leaves_an_ignored_sigint_ignored():
    """Started with SIGINT ignored (a background job without job control): it stays so; SIGTERM stops."""
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with Stopper():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)


class _Sink:
    def __init__(self) -> None:
        self.stored: list[int] = []
        self.finished: tuple | None = None

    def begin_run(self, config, *, sweep_id=None, run_key=None) -> int:  # noqa: ARG002 - sink protocol
        return 1

    def add_iteration(self, run_id, record) -> None:  # noqa: ARG002
        self.stored.append(record.number)

    def finish_run(self, run_id, summary, status, wall_time) -> None:  # noqa: ARG002
        self.finished = (status, summary.iterations)


def test_execute_stops_at_the_next_iteration_when_the_signals_own_interrupt_was_swallowed():
    """A stop recorded but whose KeyboardInterrupt never arrived (SimPy swallowed it in iteration 3):
    the iteration it landed in, the next one computed, is not stored, and the run says 'interrupted'."""
    stop, sink = Stopper(), _Sink()

    def swallowed_in_three(record, run) -> None:  # noqa: ARG001 - on_iteration signature
        if record.number == 3:
            stop.request(signal.SIGINT)

    with pytest.raises(KeyboardInterrupt):
        execute(small_config(), sink, swallowed_in_three, stop=stop)
    assert sink.stored == [1, 2, 3] and sink.finished == ("interrupted", 3)


WORKER = """
import os, signal, sys, time
from truss_des.stopping import WorkerStopper

stop = WorkerStopper().install()
os.kill(os.getpid(), signal.SIGINT)  # ignored: the sweep process decides
with stop.running():
    try:
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)
    except KeyboardInterrupt:
        print("unwound", stop.signal.name, flush=True)
        os.kill(os.getpid(), signal.SIGTERM)  # only the first unwinds: this one is ignored
        print("cleanup not cut short", flush=True)
os.kill(os.getpid(), signal.SIGTERM)  # outside a run: leave at once
time.sleep(5)
print("still here", flush=True)
"""


def test_a_worker_ignores_sigint_unwinds_its_run_once_on_sigterm_and_leaves_at_once_when_idle():
    done = subprocess.run([sys.executable, "-c", WORKER], capture_output=True, text=True, timeout=60)
    assert done.returncode == 130, done.stderr
    assert done.stdout.splitlines() == ["unwound SIGTERM", "cleanup not cut short"], done.stdout + done.stderr


def test_a_signal_that_comes_while_the_stop_signals_are_blocked_lands_when_they_are_unblocked():
    """What the background writer's start relies on (truss_des.db.background)."""
    before = signal.pthread_sigmask(signal.SIG_BLOCK, ())
    mask = StopSignalMask()
    with Stopper() as stop:
        mask.block()
        assert signal.SIGTERM in signal.pthread_sigmask(signal.SIG_BLOCK, ())
        signal.pthread_kill(threading.main_thread().ident, signal.SIGTERM)  # pending, not delivered
        assert not stop.requested
        with pytest.raises(KeyboardInterrupt):
            mask.restore()
        assert stop.signal == signal.SIGTERM
    mask.restore()  # again: harmless
    assert signal.pthread_sigmask(signal.SIG_BLOCK, ()) == before


ORPHAN = """
import multiprocessing, os, signal, sys, time


def child(ready, early):
    from truss_des.stopping import WorkerStopper

    if early:  # the parent dies before this worker has installed anything (kill -9 during start-up)
        parent = multiprocessing.parent_process().pid
        while os.getppid() == parent:
            time.sleep(0.01)
    WorkerStopper().install()
    signal.pthread_sigmask(signal.SIG_BLOCK, [signal.SIGTERM])  # no signal can end this one: only the watch
    ready.set()
    time.sleep(120)


if __name__ == "__main__":
    context = multiprocessing.get_context("spawn")
    ready = context.Event()
    early = sys.argv[1] == "early"
    process = context.Process(target=child, args=(ready, early))
    process.start()
    print(process.pid, flush=True)
    if not early:
        ready.wait(60)
        print("ready", flush=True)
    time.sleep(120)
"""


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads /proc")
@pytest.mark.parametrize("moment", ["early", "late"])
def test_a_worker_whose_parent_is_killed_leaves_at_once_even_with_sigterm_blocked(tmp_path, moment):
    """kill -9 of the parent, before the worker installed its stopper (early) or after (late, its main
    thread asleep with SIGTERM blocked, so no signal could end it): the worker is gone within seconds."""
    script = tmp_path / "orphan.py"
    script.write_text(ORPHAN)
    parent = subprocess.Popen([sys.executable, str(script), moment], stdout=subprocess.PIPE, text=True)
    try:
        worker = int(parent.stdout.readline())
        if moment == "late":
            assert parent.stdout.readline().strip() == "ready"
        assert alive(worker)
    finally:
        parent.kill()
        parent.wait(30)
    deadline = time.monotonic() + 20
    while alive(worker) and time.monotonic() < deadline:
        time.sleep(0.05)
    if alive(worker):
        os.kill(worker, signal.SIGKILL)
        pytest.fail("the worker outlived its parent")


def test_a_signal_whose_handler_raises_as_the_mask_is_blocked_leaves_the_mask_as_it_was():
    """A pending signal's handler runs as pthread_sigmask changes the mask (CPython checks for signals on
    its return): its KeyboardInterrupt, raised on entering ``with StopSignalMask():``, must not leave SIGINT
    and SIGTERM blocked for good."""

    class InterruptedAsItBlocks(StopSignalMask):
        def block(self) -> None:
            super().block()
            raise KeyboardInterrupt  # what the Stopper's handler of a pending SIGINT raises there

    before = signal.pthread_sigmask(signal.SIG_BLOCK, ())
    with pytest.raises(KeyboardInterrupt):
        with InterruptedAsItBlocks():
            pytest.fail("the interrupt should have been raised on entering")
    assert signal.pthread_sigmask(signal.SIG_BLOCK, ()) == before
