"""A run is a function of (configuration, seed): same inputs, same trace; no global random state.

Each test that simulates runs on both forms of the simulation (the ``form`` fixture of conftest).
"""

from __future__ import annotations

import random

import numpy as np
import pytest

from truss_des.config import build_config
from truss_des.sim.learner import LearningRun, learn, make_agents


def small(seed: int = 0, **learning) -> dict:
    return {"hosv": 5, "seed": seed, "learning": {"method": "e", **learning},
            "convergence": {"max_iterations": 15}}


def trace(data: dict, form: str) -> list:
    """Every iteration's outcome, steps, deadlock record and all FiredRule fields, in order."""
    records, summary = learn(build_config(data), form=form)
    return [(r.number, r.outcome, r.steps, r.deadlock, r.beams_placed, r.vertices_connected, r.fired)
            for r in records] + [summary]


@pytest.mark.parametrize("firing", ["every_step", "decision_point"])
def test_same_configuration_and_seed_give_identical_traces(firing, form):
    """Two runs of one configuration agree on every fired rule (all fields), outcome and deadlock record."""
    data = small(seed=3) | {"rules": {"firing": firing}}
    first, second = trace(data, form), trace(data, form)
    assert sum(len(item[6]) for item in first[:-1]) > 100  # the comparison covers a real trace
    assert first == second


def test_different_seeds_give_different_traces(form):
    """Seeds 0 and 1 lead to different fired-rule traces."""
    first, second = trace(small(seed=0), form), trace(small(seed=1), form)
    assert [item[6] for item in first[:-1]] != [item[6] for item in second[:-1]]


def test_global_random_state_does_not_change_a_run(form):
    """Reseeding or drawing from Python's and numpy's global generators between runs changes nothing."""
    data = small(seed=5)
    random.seed(1)
    np.random.seed(1)
    first = trace(data, form)
    random.seed(2)
    np.random.seed(2)
    random.random()
    np.random.random(10)
    assert trace(data, form) == first


def test_interleaved_runs_in_one_process_do_not_disturb_each_other(form):
    """Stepping two runs of the same configuration alternately gives each the trace of a run alone."""
    config = build_config(small(seed=2))
    alone = [r.fired for r in LearningRun(config, form=form)]
    left, right = iter(LearningRun(config, form=form)), iter(LearningRun(config, form=form))
    interleaved_left, interleaved_right = [], []
    for _ in alone:
        interleaved_left.append(next(left).fired)
        interleaved_right.append(next(right).fired)
    assert interleaved_left == alone and interleaved_right == alone


def test_each_hosv_gets_its_own_generator_and_strengths():
    """HOSVs draw from distinct streams and updating one HOSV's strengths leaves the others alone."""
    agents = make_agents(build_config({"hosv": 3, "seed": 9}))
    draws = [agent._rng.random() for agent in agents]
    assert len(set(draws)) == 3
    agents[0].strengths[0] = 0.0
    assert agents[1].strengths[0] == agents[2].strengths[0] == 0.5


def test_event_counting_does_not_change_the_trace(form):
    """Counting SimPy events (the benchmark's mode) leaves the fired-rule trace unchanged."""
    config = build_config(small(seed=4))
    plain = [r.fired for r in LearningRun(config, form=form)]
    counted = list(LearningRun(config, count_events=True, form=form))
    assert [r.fired for r in counted] == plain
    assert all(r.simpy_events > 0 for r in counted)
