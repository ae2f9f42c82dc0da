"""Lean SimPy events for the hot path: one or two of them are made per fired rule.

Each class is an ordinary :class:`simpy.events.Event` that SimPy processes like any other; only its
construction is written out. They are scheduled exactly as SimPy's own ``env.timeout(1)`` and
``a | b`` are — same time, same priority, an id from the same counter at the same moment — so a
run's event order, and hence its trace, is the one the plain SimPy forms give (a test compares
them). What they leave out is bookkeeping the model never reads: a Timeout's stored delay, and a
Condition's value, event list and callback clean-up.

Scheduling pushes onto the environment's queue as :meth:`simpy.Environment.schedule` does, without
the extra call; ``_queue``, ``_eid`` and ``_now`` are SimPy 4's environment internals.

:class:`DecisionPhase` and :class:`Step` are also reusable: an HOSV waits on one of them at a time,
so once SimPy has processed it, the HOSV's loop schedules the same object once more instead of
making a new one (``Hosv.life``; the event SimPy sees is as new: pending, with an empty callback
list, and a fresh id).
"""

from __future__ import annotations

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
        """Made but not scheduled: it looks processed until its process schedules it."""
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
    triggered and does nothing; so one that is reused (``Hosv.life``) must not wait again while
    either of its previous two events may still call it.
    """

    def __init__(self, env: simpy.Environment, first: simpy.Event, second: simpy.Event) -> None:
        self.env = env
        self.callbacks: list = []
        self._value = PENDING
        first.callbacks.append(self._check)
        second.callbacks.append(self._check)

    @classmethod
    def idle(cls, env: simpy.Environment) -> FirstOf:
        """Made for reuse (as :class:`Recurring` events are) but waiting for nothing yet: it looks processed."""
        event = cls.__new__(cls)
        event.env, event.callbacks, event._ok, event._value = env, None, True, None
        return event

    def _check(self, event: simpy.Event) -> None:
        if self._value is PENDING:
            self._ok = True
            self._value = None
            env = self.env
            heappush(env._queue, (env._now, NORMAL, next(env._eid), self))
