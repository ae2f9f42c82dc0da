"""Builders for the audit tests (no tests here): scripted deadlocks stored with the real store.

The scenarios are those of ``tests/test_sim_deadlocks.py``: one triangle (beams 0, 1 in bay 0,
beam 2 in bay 1), bays at cells 2, 3, 4, deadlock period 5, and teams of scripted roles (the
``ROLES`` of ``tests/conftest.py``) that make every roulette a single candidate, so each stored
iteration is the same deliberate deadlock. Each scenario is stored as one run of a real SQLite
file through ``open_store`` / ``begin_run`` / ``add_iteration`` / ``finish_run``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from conftest import ROLES, make_rule_set
from truss_des.config import build_config
from truss_des.db.store import open_store
from truss_des.sim.learner import LearningRun


def deadlock_config(hosv: int, firing: str = "every_step", capacity: int = 3, **learning) -> dict:
    data = {"hosv": hosv, "truss": {"triangles": 1}, "space": {"bay_capacity": capacity},
            "rules": {"firing": firing}, "iteration": {"deadlock_period": 5}}
    if learning:
        data["learning"] = learning
    return data


@dataclass(frozen=True)
class Scenario:
    """A team set up to deadlock one way, and the wait-for graph it must produce."""

    name: str
    hosv: int
    roles: tuple[str, ...]
    capacity: int
    kind: str
    graph: dict[int, tuple[int, ...]]
    cycles: tuple[tuple[int, ...], ...]
    evidence: tuple[str, ...]  # phrases the verdict's sentence must contain


SCENARIOS = (
    Scenario("a", 2, ("builder", "builder"), 3, "a", {0: (), 1: ()}, (),
             ("HOSVs 0, 1 each hold a beam (beams 0, 1)", "none is free to connect",
              "nobody is coming to connect vertex 0")),
    Scenario("a-cycle", 2, ("builder", "builder"), 1, "a", {0: (1,), 1: (0,)}, ((0, 1),),
             ("each hold a beam (beams 0, 1)",)),
    Scenario("b", 2, ("connector", "connector"), 3, "b", {0: (), 1: ()}, (),
             ("wait at or head to connecting locations (vertices 0, 1)", "none brings a beam",
              "nobody is coming to bring beams 0, 1, 2")),
    Scenario("c", 3, ("builder", "builder", "connector"), 2, "c", {0: (2,), 1: (2,), 2: (0, 1)}, ((0, 2), (1, 2)),
             ("HOSV 2 cannot get through bay 0 since step 1", "full with HOSVs 0, 1")),
    Scenario("c-passer", 4, ("idle_connector", "idle_builder", "idle_builder", "connector"), 3, "c",
             {0: (), 1: (), 2: (), 3: (0, 1, 2)}, (), ("HOSV 3 cannot get through bay 0", "full with HOSVs 0–2")),
    Scenario("other", 3, ("builder", "builder", "homebody"), 3, "other", {0: (), 1: (), 2: ()}, (),
             ("HOSV 0 waits for connection (vertex 0) since step 2, and nobody is coming", "HOSV 2 is not waiting")),
)


def team(*names: str) -> dict:
    return {index: make_rule_set(name, ROLES[name]) for index, name in enumerate(names)}


def store_run(db: Path, data: dict, rule_sets: dict, iterations: int = 1, status: str = "complete") -> int:
    """Learn ``iterations`` iterations of ``data`` with ``rule_sets`` and store them; return the run id."""
    run = LearningRun(build_config(data), rule_sets)
    with open_store(db) as store:
        run_id = store.begin_run(run.config)
        for _ in range(iterations):
            store.add_iteration(run_id, run.step())
        store.finish_run(run_id, run.summary(), status, 0.0)
    return run_id


def store_scenario(db: Path, scenario: Scenario, firing: str = "every_step", iterations: int = 1) -> int:
    return store_run(db, deadlock_config(scenario.hosv, firing, scenario.capacity), team(*scenario.roles), iterations)
