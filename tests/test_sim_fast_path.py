"""The hot path is an optimisation only: it gives the traces of the plain, readable form, bit for bit.

``Hosv.life`` (every-step firing) writes out sensing, firing and the common moves, and uses the lean
events of :mod:`truss_des.sim.events` instead of ``env.timeout(1)`` and ``request | timeout``. Here
the plain form is spelled out once more — one rule fired through ``Hosv._fire``, one move through
``Hosv._move_one_cell``, SimPy's own events — and both must give identical runs: every fired rule
with every strength update, every outcome and deadlock record. A change to one that is not made to
the other fails here.
"""

from __future__ import annotations

import pytest
import simpy

from truss_des.config import build_config
from truss_des.sim import events, hosv
from truss_des.sim.learner import learn


def plain_life(self):
    """Every-step mode as first written: the specification the hot loop must match."""
    env, world = self.env, self.world
    while not world.end.triggered:
        yield PlainDecisionPhase(env)
        if world.deadlocked_now():
            return
        action, performed = self._fire()
        if performed and action and self.task is not None and not self.at_target:
            yield from self._move_one_cell(1)
        else:
            self.blocked_since = self.blocked_bay = None
            yield env.timeout(1)


class PlainDecisionPhase(simpy.events.Event):
    """``DecisionPhase`` through SimPy's own constructor and ``Environment.schedule``."""

    def __init__(self, env: simpy.Environment) -> None:
        super().__init__(env)
        self._ok = True
        self._value = None
        env.schedule(self, events.DECISION_PRIORITY)


def run(data: dict) -> list:
    records, summary = learn(build_config(data))
    return [(r.number, r.outcome, r.steps, r.deadlock, r.beams_placed, r.vertices_connected, r.fired)
            for r in records] + [summary]


CASES = {
    "5 HOSVs, method e": {"hosv": 5, "seed": 3, "learning": {"method": "e"}},
    "10 HOSVs, method c": {"hosv": 10, "seed": 1, "learning": {"method": "c"}},
    "8 HOSVs, narrow bays": {"hosv": 8, "seed": 2, "space": {"bay_capacity": 2}, "learning": {"method": "b"}},
    "decision points": {"hosv": 7, "seed": 4, "rules": {"firing": "decision_point"}},
}


@pytest.mark.parametrize("data", CASES.values(), ids=CASES.keys())
def test_hot_path_gives_the_plain_forms_trace(data, monkeypatch):
    data = data | {"convergence": {"max_iterations": 40}}
    checks = {"FirstOf": 0}
    lean_check = events.FirstOf._check

    def counted_check(self, event):
        checks["FirstOf"] += 1
        return lean_check(self, event)

    monkeypatch.setattr(events.FirstOf, "_check", counted_check)
    fast = run(data)
    assert checks["FirstOf"] > 0  # full bays were met: the request | timeout path is covered too
    assert sum(len(item[6]) for item in fast[:-1]) > 1000

    monkeypatch.setattr(hosv.Hosv, "life", plain_life)
    monkeypatch.setattr(hosv, "DecisionPhase", PlainDecisionPhase)
    monkeypatch.setattr(hosv, "FirstOf", lambda env, first, second: first | second)
    assert run(data) == fast


def test_the_comparison_can_tell_a_different_event_order(monkeypatch):
    """Deciding before the arrivals of an instant (normal priority) changes the trace: the test has teeth."""
    data = CASES["10 HOSVs, method c"] | {"convergence": {"max_iterations": 40}}
    fast = run(data)

    class EarlyDecision(events.DecisionPhase):
        PRIORITY = simpy.events.NORMAL

    monkeypatch.setattr(hosv, "DecisionPhase", EarlyDecision)
    monkeypatch.setattr(hosv, "DECISION_PRIORITY", simpy.events.NORMAL)
    assert run(data) != fast
