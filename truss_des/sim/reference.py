"""The reference form of an HOSV's process: plain, readable, and the specification of the fast one.

As CPython keeps ``_pydecimal`` beside ``_decimal``, the model keeps its every-step loop twice. The
fast form, :meth:`Hosv.life <truss_des.sim.hosv.Hosv.life>`, writes the common cases out and reuses
the lean events of :mod:`truss_des.sim.events`; this one fires one rule through ``Hosv._fire``,
makes one move through ``Hosv._move_one_cell`` and waits on events made by SimPy's own constructors
(``env.timeout(1)``, ``request | timeout``). Both give the same run bit for bit — every fired rule,
strength update, outcome and deadlock record — which ``tests/test_sim_fast_path.py`` checks on many
configurations, and every simulation test runs on both forms.

Select it with ``simulate(..., form="reference")`` or ``LearningRun(..., form="reference")``: a
choice of implementation, not of model, so it is no field of the configuration and no part of a
run's fingerprint. In decision-point mode the two forms share
:meth:`~truss_des.sim.hosv.Hosv.life_at_decision_points`; the reference form makes its events with
the functions below instead of the lean classes.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import simpy

from truss_des.sim.events import DECISION_PRIORITY, schedule_now

if TYPE_CHECKING:
    from truss_des.sim.hosv import Hosv

FORMS = ("fast", "reference")


def life(hosv: Hosv):
    """Every-step mode as first written: a decision phase, one fired rule, one step, until the end."""
    env, world = hosv.env, hosv.world
    while not world.end.triggered:
        yield decision_phase(env)
        if world.deadlocked_now():
            return
        action, performed = hosv._fire()
        if hosv._travelling(action, performed):
            yield from hosv._move_one_cell(1)
        else:
            hosv.blocked_since = hosv.blocked_bay = None
            yield env.timeout(1)


def decision_phase(env: simpy.Environment) -> simpy.Event:
    """:class:`~truss_des.sim.events.DecisionPhase` through SimPy's own constructor and ``Environment.schedule``."""
    return schedule_now(env, simpy.Event(env), DECISION_PRIORITY)


def first_of(env: simpy.Environment, first: simpy.Event, second: simpy.Event) -> simpy.Event:
    """:class:`~truss_des.sim.events.FirstOf` as SimPy's own condition, ``first | second``."""
    return first | second
