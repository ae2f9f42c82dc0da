"""Stopping: what SIGINT and SIGTERM mean, in one place, for each kind of process truss-des starts.

A stop signal becomes a KeyboardInterrupt where it lands, so every ``finally`` and ``except
KeyboardInterrupt`` on the way out runs: the run is marked ``interrupted`` with the iterations stored
(:func:`truss_des.runner.execute`), a sweep stores or marks the runs it was computing, and the command
exits 130 (:func:`truss_des.cli.common.user_errors`). A :class:`Stopper` also *remembers* that a signal
came, because Python swallows a KeyboardInterrupt in a few places: SimPy turns one raised inside a
process into a failed process event that ``env.run(until=end)`` never raises when the iteration's end
event was scheduled first, and a finaliser or weakref callback prints "Exception ignored" and carries
on. ``execute(..., stop=stopper)`` raises it again at the next iteration (:meth:`Stopper.raise_if_requested`).

Who owns the signals, and what each process does with them:

* ``truss-des run`` and ``truss-des sweep``: ``with Stopper():`` around the command's work (the previous
  handlers are put back after it, so a command called in-process leaves none behind). SIGTERM and
  SIGINT raise KeyboardInterrupt, every time. A process started with SIGINT ignored (a shell's
  background job without job control, nohup-like wrappers) keeps ignoring it: whoever started it asked
  for that, and Python keeps it so too; SIGTERM still stops it.
* a sweep's pool worker: :class:`WorkerStopper` (installed by the pool's initializer). It ignores
  SIGINT, so that the sweep process alone decides when to stop; SIGTERM unwinds the run in progress
  once, and ends an idle or orphaned worker at once. It is started with both blocked, so that neither
  lands before the initializer has said what they mean.
* the background writer process (:mod:`truss_des.db.background`): it ignores both, and is started with
  both blocked (:class:`StopSignalMask`, :func:`ignore_stop_signals`), so that the main process
  decides what an interruption means and the writer commits what it was handed.

The stopper a process installed is found from its SIGTERM handler (:func:`installed`), so code that the
process runs on someone else's behalf (a sweep's worker function) uses the same one.
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import threading
from collections.abc import Iterable, Iterator
from typing import Any

from truss_des.errors import EXIT_INTERRUPTED

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Stopper:
    """SIGINT and SIGTERM as a KeyboardInterrupt where they land, remembered so that one swallowed there
    still stops the run at its next iteration.

    ``with Stopper() as stop:`` installs the handlers and restores the previous ones on leaving;
    :meth:`install` and :meth:`restore` do the same by hand. ``stop.signal`` is the first stop signal
    that came (None until then), ``stop.requested`` whether one did."""

    def __init__(self) -> None:
        self.signal: signal.Signals | None = None
        self._previous: dict[int, Any] = {}

    # -- the request ----------------------------------------------------------------------------

    @property
    def requested(self) -> bool:
        """Whether a stop signal came (or :meth:`request` was called)."""
        return self.signal is not None

    def request(self, signum: int = signal.SIGINT) -> None:
        """Record a stop; the first signal is the one remembered."""
        if self.signal is None:
            self.signal = signal.Signals(signum)

    def raise_if_requested(self) -> None:
        """Raise KeyboardInterrupt if a stop came: its own may have been swallowed (in SimPy, say)."""
        if self.signal is not None:
            raise KeyboardInterrupt

    @contextlib.contextmanager
    def running(self) -> Iterator[None]:
        """Around a run. The command's stopper handles a signal alike inside and outside one; a pool
        worker's does not (:class:`WorkerStopper`)."""
        yield

    def handle(self, signum: int, frame: object) -> None:  # noqa: ARG002 - signal handler signature
        """The signal handler: remember the signal, and unwind from where it landed."""
        self.request(signum)
        raise KeyboardInterrupt

    # -- installing -----------------------------------------------------------------------------

    def install(self) -> Stopper:
        """Handle SIGTERM, and SIGINT unless it is ignored; returns the stopper."""
        self._set(signal.SIGTERM, self.handle)
        # started with SIGINT ignored: whoever started us asked for that, and Python keeps it so too
        if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
            self._set(signal.SIGINT, self.handle)
        return self

    def _set(self, signum: int, handler: Any) -> None:
        """Set ``handler`` for ``signum``, remembering the one it replaces (the first time)."""
        previous = signal.signal(signum, handler)
        self._previous.setdefault(signum, previous)

    def restore(self) -> None:
        """Put back the handlers that were there before :meth:`install`."""
        while self._previous:
            signum, handler = self._previous.popitem()
            signal.signal(signum, signal.SIG_DFL if handler is None else handler)  # None: not set from Python

    def __enter__(self) -> Stopper:
        return self.install()

    def __exit__(self, *exc: object) -> None:
        self.restore()


def installed() -> Stopper | None:
    """The stopper this process installed, if any: the owner of its SIGTERM handler."""
    owner = getattr(signal.getsignal(signal.SIGTERM), "__self__", None)
    return owner if isinstance(owner, Stopper) else None


class WorkerStopper(Stopper):
    """A sweep's pool worker: the sweep process alone decides when to stop.

    Ctrl-C reaches the whole process group; workers ignore it and wait for the sweep process to send
    SIGTERM, so a run is either finished or marked interrupted, never abandoned half-way by a race. A
    SIGTERM to the whole process group reaches them directly and ends the same way. A worker also
    leaves at once when the sweep process dies (even by ``kill -9``: :func:`die_with_parent`), so no
    orphan keeps computing a run nobody will collect.

    Inside a run (:meth:`running`) SIGTERM unwinds through ``execute`` so the run is marked
    interrupted; otherwise the worker just goes (``os._exit(130)``). Only the first SIGTERM unwinds: the
    pool terminates the remaining workers once one has exited, and a second KeyboardInterrupt would cut
    short the first one's cleanup (marking the run, closing its file).
    """

    def __init__(self) -> None:
        super().__init__()
        self._running = False
        self._hook: Any = None
        self._quieted: list[logging.Logger] = []

    @contextlib.contextmanager
    def running(self) -> Iterator[None]:
        self._running = True
        try:
            yield
        finally:
            self._running = False

    def handle(self, signum: int, frame: object) -> None:  # noqa: ARG002 - signal handler signature
        if orphaned():
            # the sweep process is gone (a SIGTERM to the group after it died): nobody will collect this
            # run, the next sweep redoes it, so leave at once instead of unwinding through a pool that is dead
            os._exit(EXIT_INTERRUPTED)
        if not self._running:
            os._exit(EXIT_INTERRUPTED)  # no run to mark: just go
        if self.requested:
            return  # the first one is unwinding: let its cleanup finish
        self.request(signum)
        raise KeyboardInterrupt

    def install(self) -> WorkerStopper:
        """Ignore SIGINT, handle SIGTERM, quiet the unraisable hook, and die with the parent process.

        The pool starts a worker with both signals blocked (``ProcessExecutor._submit``): they are
        unblocked here, once they mean what they should — a SIGINT that came during start-up is
        discarded, a SIGTERM is handled now (the worker goes)."""
        self._set(signal.SIGINT, signal.SIG_IGN)
        self._set(signal.SIGTERM, self.handle)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
        self._hook, sys.unraisablehook = sys.unraisablehook, self.unraisablehook
        die_with_parent()
        return self

    def restore(self) -> None:
        super().restore()
        if self._hook is not None:
            sys.unraisablehook, self._hook = self._hook, None
        while self._quieted:
            self._quieted.pop().removeFilter(not_an_interrupt)

    def unraisablehook(self, unraisable: Any) -> None:
        """``sys.unraisablehook``: a KeyboardInterrupt that SIGTERM raised inside a finaliser or a weakref
        callback (SQLAlchemy's registry has some) is swallowed by Python, which would print it as
        "Exception ignored ... Traceback". It is our own stop signal, raised again at the next iteration
        (``execute(..., stop=...)``), so say nothing; anything else goes to the default hook."""
        if isinstance(unraisable.exc_value, KeyboardInterrupt) and self.requested:
            return
        sys.__unraisablehook__(unraisable)

    def quiet_loggers(self, names: Iterable[str]) -> None:
        """Loggers that log an exception, traceback and all, and then re-raise it (SQLAlchemy's pools
        when a connection is closed): SIGTERM's KeyboardInterrupt lands there often (each SQLite
        transaction closes its connection) and is handled like anywhere else, so it is not logged."""
        for name in names:
            logger = logging.getLogger(name)
            logger.addFilter(not_an_interrupt)
            self._quieted.append(logger)


def not_an_interrupt(record: logging.LogRecord) -> bool:
    """A logging filter: drop records of a KeyboardInterrupt (see :meth:`WorkerStopper.quiet_loggers`)."""
    return not (record.exc_info and isinstance(record.exc_info[1], KeyboardInterrupt))


def orphaned() -> bool:
    """Whether this multiprocessing child's parent is gone (it was re-parented)."""
    parent = multiprocessing.parent_process()
    return parent is not None and os.getppid() != parent.pid


def die_with_parent() -> None:
    """Leave at once (``os._exit``) when the process that started this one dies, even by ``kill -9``:
    nobody will collect this worker's run (the next sweep redoes it), and an orphan would otherwise wait
    on the pool's task queue forever (it holds that queue's write end itself, so it never sees an end of
    file).

    A daemon thread waits on the parent's sentinel (:func:`multiprocessing.parent_process`): the read end
    of a pipe whose write end the parent holds for as long as it lives, so it becomes readable when the
    parent dies, however it dies, and at once if it is already gone (a ``kill -9`` during the pool's
    start-up). Unlike a death signal (Linux's ``PR_SET_PDEATHSIG``, used before), this does not depend on
    the main thread getting back to Python to run a handler, nor on the platform. The thread is started
    with the stop signals blocked, so that they keep going to the main thread. A process that is not a
    multiprocessing child has no such parent: nothing to watch."""
    parent = multiprocessing.parent_process()
    if parent is None or parent.sentinel is None:
        return
    watch = threading.Thread(target=_exit_when_ready, args=(parent.sentinel,), name="truss-des-parent-watch",
                             daemon=True)
    with StopSignalMask():
        watch.start()


def _exit_when_ready(sentinel: int) -> None:
    """Block until ``sentinel`` is readable (the parent is gone), then end this process."""
    multiprocessing.connection.wait([sentinel])
    os._exit(EXIT_INTERRUPTED)


# -- a child that ignores stop signals (the background writer) ------------------------------------


class StopSignalMask:
    """This thread's signal mask, with SIGINT and SIGTERM blocked between :meth:`block` and :meth:`restore`
    (or inside ``with StopSignalMask():``). :meth:`restore` puts back the mask as it was when the object
    was made, and may be called again (in an ``except``, for an interruption that came just as they were
    blocked, before the code that restores them was reached).

    Blocked, not ignored, while a child is started: a signal for this process waits until the unblock
    (or goes to another thread), and the child inherits the mask through ``exec``, so it cannot die of
    one before it ignores them (:func:`ignore_stop_signals`). One that came meanwhile is raised as this
    process's KeyboardInterrupt at the unblock.
    """

    def __init__(self) -> None:
        self._mask = signal.pthread_sigmask(signal.SIG_BLOCK, ())  # as it is now (unchanged)

    def block(self) -> None:
        signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)

    def restore(self) -> None:
        signal.pthread_sigmask(signal.SIG_SETMASK, self._mask)  # one that came meanwhile lands here

    def __enter__(self) -> StopSignalMask:
        try:
            self.block()
        except BaseException:  # a signal that was pending ran its handler as the mask changed: unblock again
            self.restore()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self.restore()


def ignore_stop_signals() -> None:
    """In the child: ignore SIGINT and SIGTERM, then unblock them: one that arrived during start-up is
    discarded. The main process decides what an interruption means."""
    for signum in STOP_SIGNALS:
        signal.signal(signum, signal.SIG_IGN)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)


__all__ = ["STOP_SIGNALS", "Stopper", "StopSignalMask", "WorkerStopper", "ignore_stop_signals", "installed"]
