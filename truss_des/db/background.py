"""A background writer process: the trace is committed by a second process while the run goes on.

Why: a default run fires ~190 000 rules per second of simulation and SQLite stores ~400 000 rows per
second, so writing the trace in the simulating process costs it about a third of its time. Pickling
the same rows costs ~0.34 µs each against ~2.5 µs for SQLite, so handing whole batches of rows to a
process of their own leaves the simulation a small overhead on a machine with a spare core.

The child is a fresh interpreter (``python -m truss_des.db.background``): nothing of the parent's state
(threads, open connections) is forked into it, and unlike multiprocessing's spawn it never re-imports
the caller's ``__main__``. It opens its own connection to the same database and writes each batch it receives in
one transaction with the same :func:`~truss_des.db.writer.write_entries` the in-process writer uses,
so the rows are identical and a batch — whole iterations — is committed entirely or not at all.

Protocol, over one socket pair, each message a pickle behind an 8-byte length:

* main -> child: the :class:`~truss_des.db.database.Database` first (never on the command line: its URL
  may hold a password), then
  ``("batch", seq, entries)`` with the :class:`~truss_des.db.writer.TraceWriter`'s plain-tuple rows,
  and ``("stop",)`` at the end;
* child -> main: ``("ok", seq)`` once batch ``seq`` is committed, or ``("error", seq, message)`` —
  the StoreError message the in-process writer would have raised — after which the child exits.

One-transaction mode (``BackgroundWriter(database, one_transaction=True)``, for ``truss-des replay``, whose
iterations must be stored all or none): the first message is ``(ONE_TRANSACTION, database)``, the child
writes every batch and runs every ``("call", seq, function, args)`` — ``function(connection, *args)``, a
module-level function pickled by reference — in one transaction, replies ``("ok", seq)`` once each is
*written*, and commits only at ``("commit", seq)`` (its ``"ok"`` then means committed). A stream that ends
without it, an error, or a SIGKILL rolls everything back.

Why the main process does its I/O itself, never blocking, on the simulating thread: I/O threads made
every hand-over a GIL switch, and each switch waited for the scheduler of a machine whose other core
was busy with the child, which cost more than SQLite did. So messages are queued in memory and moved
with non-blocking ``send``/``recv`` at each store call (a queue that grows beyond
``MAX_QUEUED_BYTES`` waits for the child). The simulation never waits for the child to start up.

Trace levels: the child is sent the store's entries as :class:`~truss_des.db.writer.TraceWriter` built them,
so at a level below ``full`` (:mod:`truss_des.trace`) the rows it leaves out are neither pickled nor sent;
the child writes whatever an entry holds and never needs to know the level.

Interruptions: the main process alone decides what SIGINT and SIGTERM mean (:mod:`truss_des.stopping`
says what each process does with them). The child runs in a session
of its own, so a Ctrl-C in the terminal or a ``kill -TERM -<pgid>`` of the command's process group never
reaches it, and it ignores both signals, so one sent to every process of the command (``pkill``, systemd
stopping a service's cgroup, a batch scheduler ending a job) does not kill it either: the main process
marks the run interrupted after the child has committed what it was handed. The child starts with both
signals blocked (they are blocked around its start in the main process; the mask is inherited through
``exec``), so one arriving while it imports is discarded, not fatal. A KeyboardInterrupt that lands
inside the bookkeeping of a transfer marks the stream *broken*: the store then closes its sending side, the child
commits the whole messages it has and exits at the cut one, and the run's ``iterations`` is counted
from what is stored. The child exits, writing nothing more, whenever its socket reaches end of file,
so a main process killed with SIGKILL leaves neither a writer process nor a half batch behind. To stop a
writer by hand, SIGKILL it: its transaction in progress is rolled back, and the main process reports the
batches it had not committed as a StoreError.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import selectors
import socket
import struct
import subprocess
import sys
import time
from collections import deque
from collections.abc import Iterator

from truss_des.db.database import Database
from truss_des.db.engine import DATABASE_ERRORS, translate
from truss_des.db.writer import write_entries
from truss_des.errors import StoreError
from truss_des.stopping import StopSignalMask, ignore_stop_signals

HEADER = struct.Struct("!Q")
ONE_TRANSACTION = "one-transaction"  # the first message's mark of a writer that commits once, when told
MAX_QUEUED_BYTES = 64 * 2**20  # pickled batches not yet taken by the child; beyond that the run waits
STOP_TIMEOUT = 120.0  # seconds close() waits for the child to commit and exit before killing it


def _frame(message: object) -> bytes:
    payload = pickle.dumps(message, protocol=pickle.HIGHEST_PROTOCOL)
    return HEADER.pack(len(payload)) + payload


class BackgroundWriter:
    """The main-process side: queues batches for the writer process and tracks what it committed."""

    def __init__(self, database: Database, *, one_transaction: bool = False) -> None:
        """``one_transaction``: the child writes every batch (and runs every :meth:`call`) in a single
        transaction, committed only by :meth:`commit` — rolled back if the stream ends without it
        (``truss-des replay``: all of its iterations or none)."""
        self._database = database
        ours, theirs = socket.socketpair()
        mask = StopSignalMask()  # the mask as it is now (unchanged): restored whatever happens
        process = None
        try:
            # blocked, not ignored, in this thread while the child starts: a signal for this process waits
            # until the unblock below (or goes to another thread), and the child inherits the mask through
            # exec, so it cannot die of one before it ignores them (ignore_stop_signals)
            mask.block()
            try:
                process = subprocess.Popen(
                    [sys.executable, "-m", "truss_des.db.background", str(theirs.fileno())],
                    pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                    start_new_session=True)
            finally:
                theirs.close()  # only the child holds its end: its exit is our end of file, and ours its
                mask.restore()  # one that came meanwhile lands here
            ours.setblocking(False)
        except BaseException:
            # a KeyboardInterrupt at the unblock above, or one already on its way as the signals were
            # blocked (then raised before the finally): unblock, and stop the child, sent nothing yet,
            # rather than leave it waiting for a URL until this process exits
            mask.restore()
            theirs.close()
            ours.close()
            if process is not None:
                process.kill()
                process.wait()
            raise
        self._process = process
        self._sock = ours
        first = (ONE_TRANSACTION, database) if one_transaction else database
        self._out: deque[memoryview] = deque([memoryview(_frame(first))])
        self._queued = 0  # bytes in self._out (approximate: only used to bound memory)
        self._in = bytearray()
        self._handed = 0  # batches queued
        self._last: list | None = None  # the entries of the batch queued last (the very list)
        self._committed = 0  # highest batch the child acknowledged as committed
        self._gone = False  # the child's end is closed: it exited or died
        self._broken = False  # an exception cut a transfer's bookkeeping: send nothing more
        self._error: StoreError | None = None
        self._reported = False

    # -- moving bytes (main thread, never blocking) ---------------------------------------------

    @contextlib.contextmanager
    def _bookkeeping(self) -> Iterator[None]:
        """Any exception (a KeyboardInterrupt above all) in here may have cut a message: stop sending."""
        try:
            yield
        except BaseException:
            self._broken = True
            raise

    def _transfer(self) -> None:
        """Send what the socket takes, read every reply that arrived; returns at once."""
        if self._gone or self._broken:
            return
        with self._bookkeeping():
            try:
                while self._out:
                    sent = self._sock.send(self._out[0])
                    self._queued -= sent
                    if sent == len(self._out[0]):
                        self._out.popleft()
                    else:
                        self._out[0] = self._out[0][sent:]
                        break
            except BlockingIOError:
                pass
            except OSError:  # the child is gone; its last words (an error, say) may still be readable
                self._out.clear()
            try:
                while True:
                    data = self._sock.recv(1 << 16)
                    if not data:
                        self._gone = True
                        break
                    self._in += data
            except BlockingIOError:
                pass
            except OSError:
                self._gone = True
            self._read_replies()

    def _read_replies(self) -> None:
        while len(self._in) >= HEADER.size:
            (size,) = HEADER.unpack_from(self._in)
            if len(self._in) < HEADER.size + size:
                return
            reply = pickle.loads(self._in[HEADER.size:HEADER.size + size])
            del self._in[:HEADER.size + size]
            if reply[0] == "ok":
                self._committed = max(self._committed, reply[1])
            elif self._error is None:
                self._error = StoreError(reply[2])

    def _await(self, done) -> None:
        """Transfer until ``done()`` or nothing more can happen; a KeyboardInterrupt here is harmless."""
        with selectors.DefaultSelector() as selector:
            selector.register(self._sock, selectors.EVENT_READ)
            while True:
                self._transfer()
                if done() or self._gone or self._broken or self._error is not None:
                    return
                events = selectors.EVENT_READ | (selectors.EVENT_WRITE if self._out else 0)
                selector.modify(self._sock, events)
                selector.select(1.0)

    # -- what the store calls -------------------------------------------------------------------

    def pump(self) -> None:
        """Move queued bytes on (called once per iteration: cheap when nothing is queued)."""
        if self._out:
            self._transfer()

    def submit(self, entries: list) -> None:
        """Queue whole iterations for the child; returns at once unless MAX_QUEUED_BYTES are waiting."""
        self._raise_failure()
        frame = memoryview(_frame(("batch", self._handed + 1, entries)))  # interrupted here: nothing handed
        with self._bookkeeping():
            self._out.append(frame)
            self._handed += 1
            self._queued += len(frame)
            self._last = entries
        self._transfer()
        if self._queued > MAX_QUEUED_BYTES:
            self._await(lambda: self._queued <= MAX_QUEUED_BYTES // 2)
            self._raise_failure()

    def call(self, function, *args) -> None:
        """Queue ``function(connection, *args)`` for the child, run in order with the batches (a module-level
        function: it is pickled by reference); its StoreError is the child's failure."""
        self._raise_failure()
        frame = memoryview(_frame(("call", self._handed + 1, function, args)))
        with self._bookkeeping():
            self._out.append(frame)
            self._handed += 1
            self._queued += len(frame)
        self._transfer()

    def commit(self) -> None:
        """One-transaction mode: wait until the child has written everything and committed it; raise its
        failure (then nothing is committed)."""
        self._raise_failure()
        with self._bookkeeping():
            self._out.append(memoryview(_frame(("commit", self._handed + 1))))
            self._handed += 1
        self.wait()

    def holds(self, entries: list) -> bool:
        """Whether ``entries`` — the very list — was queued by the last :meth:`submit` (an interruption
        that lands after it returned, before the caller forgot them, leaves the caller holding them)."""
        return entries is self._last

    def failure(self) -> StoreError | None:
        """The child's error, or an error saying it stopped before committing what it was handed."""
        if self._broken:
            return self._error or StoreError(
                f"handing iterations to the background writer for {self._database.shown} was interrupted; "
                "they are not stored")
        if self._error is None and self._gone and self._committed < self._handed:
            with contextlib.suppress(subprocess.TimeoutExpired):
                self._process.wait(timeout=5)
            self._error = StoreError(
                f"the background writer for {self._database.shown} stopped (exit code {self._process.returncode}) "
                "before committing every batch; the iterations it had not committed are not stored")
        return self._error

    def _raise_failure(self) -> None:
        error = self.failure()
        if error is not None:
            self._reported = True
            raise error

    def wait(self) -> None:
        """Block until every queued batch is committed; raise the child's failure if it had one."""
        self._await(lambda: self._committed >= self._handed)
        self._raise_failure()

    def settle(self) -> StoreError | None:
        """For a run cut short: wait until the child has stopped writing (it committed everything,
        failed, or — the stream broken — committed what it had and exited). Returns a database failure
        not yet raised, once; a broken stream is not one (the interruption that broke it is on its way)."""
        if self._broken:
            self._stop_child()
            return None
        self._await(lambda: self._committed >= self._handed)
        error = self.failure()
        if error is None or self._reported:
            return None
        self._reported = True
        return error

    def close(self) -> StoreError | None:
        """Let the child commit what it was handed and exit; returns a failure not yet raised, if any."""
        if not (self._gone or self._broken):
            self._out.append(memoryview(_frame(("stop",))))
            self._await(lambda: False)  # until the child closes its end
        failure = self.settle()
        self._stop_child()
        self._sock.close()
        return failure

    def _stop_child(self) -> None:
        """Close our sending side (the child sees end of file after its whole messages) and reap it.

        Until it exits, its replies are read (and dropped: what is stored is counted from the database),
        so a child with many batches left is never stuck writing a reply nobody reads."""
        with contextlib.suppress(OSError):
            self._sock.shutdown(socket.SHUT_WR)
        deadline = time.monotonic() + STOP_TIMEOUT
        with contextlib.suppress(OSError), selectors.DefaultSelector() as selector:
            selector.register(self._sock, selectors.EVENT_READ)
            while self._process.poll() is None and time.monotonic() < deadline:
                if selector.select(1.0) and not self._sock.recv(1 << 16):
                    break  # its end is closed: it is exiting
        try:
            self._process.wait(max(deadline - time.monotonic(), 0.1))
        except subprocess.TimeoutExpired:  # pragma: no cover - a child that neither commits nor fails
            self._process.kill()  # SIGKILL (it ignores SIGTERM) mid-transaction: the database rolls it back
            self._process.wait(10)
        self._gone = True


# -- the writer process -----------------------------------------------------------------------------


def _receive(sock: socket.socket) -> object | None:
    """The next whole message, or None at end of file (a message cut short is dropped)."""
    header = _read_exact(sock, HEADER.size)
    if header is None:
        return None
    payload = _read_exact(sock, HEADER.unpack(header)[0])
    return None if payload is None else pickle.loads(payload)


def _read_exact(sock: socket.socket, size: int) -> bytearray | None:
    buffer = bytearray(size)
    view, got = memoryview(buffer), 0
    while got < size:
        try:
            n = sock.recv_into(view[got:])
        except OSError:
            return None
        if n == 0:
            return None
        got += n
    return buffer


def _reply(sock: socket.socket, message: tuple) -> bool:
    try:
        sock.sendall(_frame(message))
        return True
    except OSError:
        return False


def serve(sock: socket.socket) -> None:
    """Commit each batch received, in order, one transaction each, until ("stop",) or end of file; in
    one-transaction mode (the first message is ``(ONE_TRANSACTION, database)``) write them all, and run
    each ``("call", seq, function, args)``, in one transaction committed at ``("commit", seq)`` alone."""
    database = _receive(sock)
    if database is None:
        return
    single = isinstance(database, tuple) and database[:1] == (ONE_TRANSACTION,)
    if single:
        database = database[1]
    closer = contextlib.ExitStack()
    try:
        connection = closer.enter_context(database.connect(doing="connecting to"))
    except StoreError as exc:
        _reply(sock, ("error", 0, str(exc)))
        return
    try:
        transaction = connection.begin() if single else None  # never committed unless told: rolled back at close
        while True:
            message = _receive(sock)
            if message is None or message[0] == "stop":
                return  # end of file: the main process is gone, or stopped sending after a cut message
            seq = message[1]
            try:
                if transaction is None:
                    with connection.begin():
                        write_entries(connection, message[2])
                elif message[0] == "batch":
                    write_entries(connection, message[2])
                elif message[0] == "call":
                    message[2](connection, *message[3])
                else:  # "commit"
                    transaction.commit()
                    _reply(sock, ("ok", seq))
                    return
            except StoreError as exc:
                _reply(sock, ("error", seq, str(exc)))
                return
            except DATABASE_ERRORS as exc:
                _reply(sock, ("error", seq, str(translate(exc, database, "writing iterations to"))))
                return
            except Exception as exc:  # noqa: BLE001 - whatever it is, the main process must hear of it
                _reply(sock, ("error", seq, f"the background writer failed while writing iterations to "
                                            f"{database.shown}: {type(exc).__name__}: {exc}"))
                return
            if not _reply(sock, ("ok", seq)):
                return
    finally:
        with contextlib.suppress(StoreError):  # every batch acknowledged is committed: closing adds nothing
            closer.close()


if __name__ == "__main__":
    ignore_stop_signals()  # the main process decides what an interruption means
    with socket.socket(fileno=int(sys.argv[1])) as channel:
        serve(channel)
    # its connection is closed and every batch it acknowledged committed: nothing is left for the
    # interpreter's finalization to do but free memory, which took ~0.12 s of the main process's wait for
    # this exit at the end of every run and replay
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)
