"""The one module that touches SimPy's internals: lean events for the hot path, and the helpers around them.

Everything here that reads or writes a private attribute of SimPy — the environment's ``_queue``,
``_eid`` and ``_now``, an event's ``_ok`` and ``_value``, a process's ``_generator`` and ``_target``,
an object's ``__dict__`` — does so because the model needs it for speed or for freeing memory, and
does so here only, so that a SimPy release that moves them (the dependency is bounded to ``<5``)
means reading one module. The rest of the package uses SimPy's public API and these named helpers.

The lean events are ordinary :class:`simpy.events.Event` objects that SimPy processes like any
other; only their construction is written out. They are scheduled exactly as SimPy's own
``env.timeout(1)`` and ``a | b`` are — same time, same priority, an id from the same counter at the
same moment — so a run's event order, and hence its trace, is the one the plain SimPy forms of
:mod:`truss_des.sim.reference` give (``tests/test_sim_fast_path.py`` compares the two). What they
leave out is bookkeeping the model never reads: a Timeout's stored delay, and a Condition's value,
event list and callback clean-up. Scheduling pushes onto the environment's queue as
:meth:`simpy.Environment.schedule` does, without the extra call.

:class:`DecisionPhase` and :class:`Step` are also reusable: an HOSV waits on one of them at a time,
so once SimPy has processed it, the HOSV's loop schedules the same object once more instead of
making a new one (``Hosv.life``, through :func:`scheduler`; the event SimPy sees is as new: pending,
with an empty callback list, and a fresh id). :class:`FirstOf` is reused too.
"""

from __future__ import annotations

from collections.abc import Iterator
from heapq import heappush

import simpy
from simpy.events import NORMAL, PENDING

DECISION_PRIORITY = 2  # after every normal-priority event (arrivals, connections, the end) of the same instant


class Recurring(simpy.events.Event):
    """An event its one process schedules again and again, at ``DELAY`` from now with ``PRIORITY``."""

    DELAY = 0
    PRIORITY = NORMAL

    def __init__(self, env: simpy.Environment) -> None:
        """Made and scheduled, as ``env.timeout(DELAY)`` would be."""
        self.env = env
        self.callbacks: list | None = []
        self._ok = True
        self._value = None
        heappush(env._queue, (env._now + self.DELAY, self.PRIORITY, next(env._eid), self))

    @classmethod
    def idle(cls, env: simpy.Environment):
        """Made but not scheduled: it looks processed until its process schedules it (with :func:`scheduler`)."""
        event = cls.__new__(cls)
        event.env, event.callbacks, event._ok, event._value = env, None, True, None
        return event


class DecisionPhase(Recurring):
    """An event that fires *now*, but after all normal-priority events of this instant.

    Every step has two phases: first all HOSVs finish the moves of the previous step (arrivals, the
    routine, releases), then — before anyone decides — every wait is checked against the deadlock
    period (:meth:`World.deadlocked_now`), then they decide. Without this, an HOSV processed early at
    time s could fire a rule before another HOSV's arrival at s completes the truss, and a fired rule
    after the end would be reinforced. The iteration's end event is normal priority, so it always
    comes before the decisions of its instant.
    """

    PRIORITY = DECISION_PRIORITY


class Step(Recurring):
    """``env.timeout(1)``: one step of simulated time."""

    DELAY = 1


class FirstOf(simpy.events.Event):
    """``first | second`` for two pending events that cannot fail (a bay request and a timeout).

    Triggered, at normal priority, by whichever of the two is processed first — as SimPy's
    Condition is, at the same moment — with the value ``None``. The later one's callback finds it
    no longer ``waiting`` and does nothing; so one that is reused must not wait again while either
    of its previous two events may still call it.

    Reuse (``Hosv.life``, written out there for speed): set ``callbacks`` to a new list and
    ``waiting`` to True, and append :meth:`_check` to the two new events' callbacks. A reused one's
    SimPy value stays ``None`` while it waits, which nothing reads: SimPy reads an event's value
    only when it processes it, and this one is scheduled only by :meth:`_check`.
    """

    def __init__(self, env: simpy.Environment, first: simpy.Event, second: simpy.Event) -> None:
        self.env = env
        self.callbacks: list = []
        self._value = PENDING
        self.waiting = True
        first.callbacks.append(self._check)
        second.callbacks.append(self._check)

    @classmethod
    def idle(cls, env: simpy.Environment) -> FirstOf:
        """Made for reuse (as :class:`Recurring` events are) but waiting for nothing yet: it looks processed."""
        event = cls.__new__(cls)
        event.env, event.callbacks, event._ok, event._value, event.waiting = env, None, True, None, False
        return event

    def _check(self, event: simpy.Event) -> None:
        if self.waiting:
            self.waiting = False
            self._ok = True
            self._value = None
            env = self.env
            heappush(env._queue, (env._now, NORMAL, next(env._eid), self))


# --- helpers for the plain forms and the hot loop --------------------------------------------------


def schedule_now(env: simpy.Environment, event: simpy.Event, priority: int) -> simpy.Event:
    """Trigger ``event`` (value None) and schedule it for now with ``priority``, through SimPy's own
    :meth:`~simpy.Environment.schedule`: what ``event.succeed()`` does, at a priority of one's choosing."""
    event._ok = True
    event._value = None
    env.schedule(event, priority)
    return event


def scheduler(env: simpy.Environment) -> tuple[list, Iterator[int]]:
    """The environment's event queue and event-id counter, for a loop too hot for a call per event.

    With them, ``heappush(queue, (time, priority, next(ids), event))`` schedules ``event`` exactly as
    :meth:`simpy.Environment.schedule` does (the queue's entries are SimPy 4's ``(time, priority, id,
    event)``), for an event that is already triggered, such as a :class:`Recurring` one made idle.
    """
    return env._queue, env._eid


def withdraw_request(resource: simpy.Resource, request: simpy.resources.resource.Request) -> None:
    """``request.cancel()`` for a request known to be still waiting: it leaves the resource's queue."""
    resource.put_queue.remove(request)


# --- freeing an ended iteration --------------------------------------------------------------------


def close_process(process: simpy.Process) -> None:
    """Finish a process that will never be resumed and cut it from the event it waits for.

    Its generator's frame goes (and with it the requests it holds, which name the process), and the
    event no longer refers back to the process through its callback list.
    """
    process._generator.close()
    target = process._target
    if target is not None and target.callbacks:
        target.callbacks = None
    process._target = None


def clear(obj: simpy.Environment | simpy.Resource) -> None:
    """Drop everything an ended environment or resource holds: both refer to themselves (their event
    constructors are bound methods stored on them), which only the garbage collector would undo."""
    obj.__dict__.clear()
