"""The fast form is an optimisation only: it gives the runs of the reference form, bit for bit.

``Hosv.life`` (every-step firing) writes out firing and the common moves and uses the reusable lean
events of :mod:`truss_des.sim.events`; :mod:`truss_des.sim.reference` is the plain form — one rule
fired through ``Hosv._fire``, one move through ``Hosv._move_one_cell``, SimPy's own events — and in
decision-point mode the two forms differ in their events only. Every simulation test runs on both
forms (the ``form`` fixture of conftest); here the two are compared directly, on many
configurations: every fired rule with every strength update, every outcome and deadlock record,
the number of SimPy events processed and the run summary. A change to one that is not made to the
other fails here.
"""

from __future__ import annotations

import pytest
import simpy
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from truss_des.config import METHODS, build_config
from truss_des.sim import events, hosv
from truss_des.sim.learner import LearningRun


def run(data: dict, form: str) -> list:
    """Everything a run leaves, iteration by iteration, with the SimPy events each one processed."""
    learning = LearningRun(build_config(data), count_events=True, form=form)
    return [(r.number, r.outcome, r.steps, r.deadlock, r.beams_placed, r.vertices_connected, r.simpy_events,
             r.fired) for r in learning] + [learning.summary()]


CASES = {
    "5 HOSVs, method e": {"hosv": 5, "seed": 3, "learning": {"method": "e"}},
    "10 HOSVs, method c": {"hosv": 10, "seed": 1, "learning": {"method": "c"}},
    "8 HOSVs, narrow bays": {"hosv": 8, "seed": 2, "space": {"bay_capacity": 2}, "learning": {"method": "b"}},
    "decision points": {"hosv": 7, "seed": 4, "rules": {"firing": "decision_point"}},
    "7 HOSVs, method a, bays of one": {"hosv": 7, "seed": 6, "space": {"bay_capacity": 1},
                                       "learning": {"method": "a"}},
    "9 HOSVs, method d, long corridor": {"hosv": 9, "seed": 7, "learning": {"method": "d"},
                                         "space": {"jem_distance": 3, "bay_spacing": 2, "bay_capacity": 2}},
    "complete rule set, zero strength stays": {
        "hosv": 6, "seed": 8, "space": {"bay_capacity": 2}, "rules": {"rule_set": "complete"},
        "iteration": {"max_steps": 120}, "learning": {"method": "e", "zero_strength": "stay", "initial_strength": 0.3}},
    "choices, waiting scope, short period": {
        "hosv": 8, "seed": 9, "space": {"bay_capacity": 2}, "iteration": {"deadlock_period": 4},
        "learning": {"method": "c", "sequence": "choices", "deadlock_scope": "waiting"}},
    "decision points, bays of one, method b": {"hosv": 6, "seed": 10, "space": {"bay_capacity": 1},
                                               "rules": {"firing": "decision_point"}, "learning": {"method": "b"}},
    # issue 15: faulty HOSVs run the process of truss_des/sim/faults.py in both forms, beside fast healthy ones
    "faults of every mode, 8 HOSVs": {
        "hosv": 8, "seed": 11, "convergence": {"max_iterations": 12}, "faults": {"events": [
            {"hosv": 0, "iteration": 2, "step": 7, "mode": "slow", "factor": 2.5},
            {"hosv": 3, "iteration": 3, "step": 12, "mode": "sensor", "field": "location", "value": 3},
            {"hosv": 5, "iteration": 4, "step": 20, "mode": "stop", "recover_after": 3},
            {"hosv": 6, "iteration": 5, "step": 9, "mode": "leave"}]}},
    "random faults, decision points": {"hosv": 7, "seed": 12, "convergence": {"max_iterations": 12},
                                       "rules": {"firing": "decision_point"},
                                       "faults": {"rate": 0.1, "random": {"mode": "slow", "factor": 2.0}}},
    "Q-learning, narrow bays": {"hosv": 8, "seed": 11, "space": {"bay_capacity": 2},
                                "learning": {"learner": "q-learning", "q_epsilon": 0.3}},
    "Q-learning, complete rule set, decision points": {
        "hosv": 6, "seed": 12, "space": {"bay_capacity": 2}, "rules": {"rule_set": "complete", "firing": "decision_point"},
        "learning": {"learner": "q-learning", "q_epsilon_decay": 1.0}},
}


@pytest.mark.parametrize("data", CASES.values(), ids=CASES.keys())
def test_fast_form_gives_the_reference_forms_runs(data, monkeypatch):
    data = data | {"convergence": {"max_iterations": 40}}
    checks = {"FirstOf": 0}
    lean_check = events.FirstOf._check

    def counted_check(self, event):
        checks["FirstOf"] += 1
        return lean_check(self, event)

    monkeypatch.setattr(events.FirstOf, "_check", counted_check)
    fast = run(data, "fast")
    assert checks["FirstOf"] > 0  # full bays were met: the request | timeout path is covered too
    assert sum(len(item[-1]) for item in fast[:-1]) > 250  # a real trace (decision points fire seldom)

    checks["FirstOf"] = 0
    assert run(data, "reference") == fast
    assert checks["FirstOf"] == 0  # the reference form waits on SimPy's own request | timeout


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.fixed_dictionaries({
    "hosv": st.integers(1, 9),
    "seed": st.integers(0, 2**63 - 1),
    "truss": st.fixed_dictionaries({"triangles": st.integers(1, 4)}),
    "space": st.fixed_dictionaries({"jem_distance": st.integers(1, 3), "bay_spacing": st.integers(1, 2),
                                    "bay_capacity": st.integers(1, 4)}),
    "learning": st.fixed_dictionaries({"method": st.sampled_from(METHODS),
                                       "zero_strength": st.sampled_from(["uniform", "stay"]),
                                       "initial_strength": st.floats(0.0, 1.0),
                                       "learner": st.sampled_from(["profit-sharing", "q-learning"]),
                                       "q_epsilon": st.floats(0.0, 1.0)}),
    "rules": st.fixed_dictionaries({"firing": st.sampled_from(["every_step", "decision_point"]),
                                    "rule_set": st.sampled_from(["paper", "complete"])}),
    "iteration": st.fixed_dictionaries({"deadlock_period": st.none() | st.integers(1, 25),
                                        "max_steps": st.integers(10, 250)}),
    "convergence": st.just({"max_iterations": 4}),
}))
def test_both_forms_agree_on_random_configurations(data):
    """Random small configurations (team, truss, corridor, rules, learning): the forms give the same run."""
    assert run(data, "reference") == run(data, "fast")


def test_the_reference_form_does_not_run_the_fast_loop(monkeypatch):
    """The reference form is really another implementation: it runs with Hosv.life out of action."""
    data = CASES["8 HOSVs, narrow bays"] | {"convergence": {"max_iterations": 3}}
    fast = run(data, "fast")

    def broken(self):
        raise AssertionError("the fast loop ran")
        yield  # pragma: no cover

    monkeypatch.setattr(hosv.Hosv, "life", broken)
    assert run(data, "reference") == fast


def test_the_comparison_can_tell_a_different_event_order(monkeypatch):
    """Deciding before the arrivals of an instant (normal priority) changes the trace: the test has teeth."""
    data = CASES["10 HOSVs, method c"] | {"convergence": {"max_iterations": 40}}
    reference = run(data, "reference")

    class EarlyDecision(events.DecisionPhase):
        PRIORITY = simpy.events.NORMAL

    monkeypatch.setattr(hosv, "DecisionPhase", EarlyDecision)
    assert run(data, "fast") != reference


def test_an_unknown_form_is_refused():
    """A misspelt form is an error, not a silent fall-back to one of the two."""
    with pytest.raises(ValueError, match="'slow'"):
        LearningRun(build_config({"hosv": 2}), form="slow")
