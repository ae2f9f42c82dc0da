"""Running one learning run end to end: the only place where the simulation meets storage.

The simulation yields typed records (:mod:`truss_des.sim.records`); a *sink* stores them. The
sink protocol is small on purpose — begin, one call per iteration, finish — so the database layer
(:mod:`truss_des.db`), a test double or nothing at all can sit behind it. Interruptions are not
swallowed: the sink is told the run was ``interrupted`` (or ``failed``) and the exception goes on.

Python itself swallows a KeyboardInterrupt in a few places, and the simulation is one: SimPy turns an
exception raised inside a process into a failed process event, and when the iteration's end event is
already scheduled ahead of it, ``env.run(until=end)`` returns at the end and the failure is never
raised (a finaliser, too, prints "Exception ignored" and carries on). A caller that turns signals into
KeyboardInterrupt passes its :class:`~truss_des.stopping.Stopper` as ``stop``, and :func:`execute`
raises one itself at the next iteration when a signal came and its KeyboardInterrupt did not arrive:
the iteration it landed in, cut where SimPy caught it, is not stored.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Protocol

from truss_des.config import Config
from truss_des.sim.learner import LearningRun
from truss_des.sim.records import IterationRecord, RunSummary
from truss_des.stopping import Stopper


class RunSink(Protocol):
    """Where a run's records go. Implemented by :class:`truss_des.db.store.RunStore`."""

    def begin_run(self, config: Config, *, sweep_id: int | None = None, run_key: str | None = None) -> int: ...

    def add_iteration(self, run_id: int, record: IterationRecord) -> None: ...

    def finish_run(self, run_id: int, summary: RunSummary | None, status: str, wall_time: float) -> None: ...


@dataclass(frozen=True)
class RunResult:
    """What a finished run reports: its summary, where it was stored, and how long it took."""

    run_id: int | None
    summary: RunSummary
    wall_time: float
    fired_rules: int


def execute(
    config: Config,
    sink: RunSink | None = None,
    on_iteration: Callable[[IterationRecord, LearningRun], None] | None = None,
    *,
    sweep_id: int | None = None,
    run_key: str | None = None,
    stop: Stopper | None = None,
) -> RunResult:
    """Learn until convergence or budget, storing every iteration in ``sink`` when one is given.

    ``stop.requested`` (a stop signal came) interrupts the run before the next iteration is stored, as
    the signal's own KeyboardInterrupt would have if it had not been swallowed."""
    started = time.perf_counter()
    run = LearningRun(config)
    run_id = sink.begin_run(config, sweep_id=sweep_id, run_key=run_key) if sink is not None else None
    fired = 0
    stored = 0  # iterations handed to the sink: an unfinished run's summary counts only those
    try:
        for record in run:
            if stop is not None:
                stop.raise_if_requested()  # its own was swallowed (in SimPy, say): this iteration may be cut
            fired += record.fired_count
            if sink is not None:
                sink.add_iteration(run_id, record)
            stored = record.number
            if on_iteration is not None:
                on_iteration(record, run)
        if stop is not None:
            stop.raise_if_requested()  # it came, and was swallowed, while the last iteration was stored
    except KeyboardInterrupt:
        if sink is not None:
            sink.finish_run(run_id, _partial(run, stored), "interrupted", time.perf_counter() - started)
        raise
    except BaseException:
        if sink is not None:
            sink.finish_run(run_id, _partial(run, stored), "failed", time.perf_counter() - started)
        raise
    summary = run.summary()
    wall = time.perf_counter() - started
    if sink is not None:
        sink.finish_run(run_id, summary, "complete", wall)
    return RunResult(run_id, summary, wall, fired)


def _partial(run: LearningRun, stored: int) -> RunSummary:
    """The summary of a run cut short: ``iterations`` is what was stored, not the iteration in progress."""
    return replace(run.summary(), iterations=stored)
