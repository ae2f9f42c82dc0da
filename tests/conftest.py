"""Shared fixtures: scripted rule sets that make the roulette deterministic, and one-iteration runs.

A scripted rule set has exactly one rule for every local state its HOSV can reach, so roulette
selection has a single candidate and always picks it (under ``zero_strength = "uniform"`` even at
strength 0). Giving each HOSV a role through ``rule_sets={index: RuleSet}`` scripts a whole team.

The simulation exists in two forms, the fast one and the plain reference one
(:mod:`truss_des.sim.reference`); the ``form`` fixture runs each test that simulates on both, and
``run_once`` simulates with it.
"""

from __future__ import annotations

import signal
from collections.abc import Callable
from typing import Any

import pytest

from truss_des.config import Config, build_config
from truss_des.sim.learner import Episode, make_agents, simulate
from truss_des.sim.reference import FORMS
from truss_des.sim.rules import RuleSet, rule_set_from_mapping
from truss_des.sim.truss import Truss

# A shell starts a job it runs in the background without job control (`pytest ... &` in a script, a
# tool that runs commands that way) with SIGINT and SIGQUIT ignored, and an ignored signal stays ignored
# through fork and exec: every truss-des process the tests start would then ignore the SIGINT they send
# it (Python installs no KeyboardInterrupt handler for an ignored SIGINT), and a test of Ctrl-C waits
# for a run that goes on and on. Tests of Ctrl-C mean a terminal's Ctrl-C: SIGINT gets Python's usual
# handler here, so the commands they start begin with its default action as in a terminal.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# condition "previous-action location beams-remain connected" -> action
# actions: 0 stay, 1 bring a beam to a construction location, 2 go to a connecting location, 3 back to the JEM
ROLES: dict[str, list[tuple[str, int]]] = {
    # bring a beam, hold it until it is connected, go back for another; stay at the JEM when none are left
    "builder": [("# 0 1 #", 1), ("1 3 # #", 1), ("# 1 # 0", 0), ("# 1 # 1", 3), ("3 3 # #", 3), ("# 0 0 #", 0)],
    # go to the leftmost free connecting location, wait for its beams, then go on to the next one
    "connector": [("# 0 1 #", 2), ("# 0 0 #", 2), ("2 3 # #", 2), ("# 2 # 0", 0), ("# 2 # 1", 2)],
    # like builder and connector, but stay where they are once their beam or vertex is connected
    "idle_builder": [("# 0 1 #", 1), ("1 3 # #", 1), ("# 1 # 0", 0), ("# 1 # 1", 0)],
    "idle_connector": [("# 0 1 #", 2), ("2 3 # #", 2), ("# 2 # 0", 0), ("# 2 # 1", 0)],
    # never leave the JEM
    "homebody": [("# 0 # #", 0)],
}


def make_rule_set(name: str, rules: list[tuple[str, int]], strengths: list[float] | None = None) -> RuleSet:
    """A validated rule set from (condition, action) pairs, optionally with explicit strengths."""
    entries: list[dict[str, Any]] = [{"condition": c, "action": a} for c, a in rules]
    for entry, strength in zip(entries, strengths or []):
        entry["strength"] = strength
    return rule_set_from_mapping({"name": name, "rules": entries}, name)


@pytest.fixture
def rule_set() -> Callable[..., RuleSet]:
    """``rule_set(name, [(condition, action), ...], strengths=None)`` -> a validated RuleSet."""
    return make_rule_set


@pytest.fixture
def roles() -> dict[str, RuleSet]:
    """The scripted roles of ``ROLES`` as rule sets, by name."""
    return {name: make_rule_set(name, rules) for name, rules in ROLES.items()}


@pytest.fixture
def team(roles: dict[str, RuleSet]) -> Callable[..., dict[int, RuleSet]]:
    """``team("builder", "builder", "connector")`` -> {0: builder, 1: builder, 2: connector}."""

    def build(*names: str) -> dict[int, RuleSet]:
        return {index: roles[name] for index, name in enumerate(names)}

    return build


@pytest.fixture(params=FORMS)
def form(request: pytest.FixtureRequest) -> str:
    """Each form of the simulation in turn ("fast", "reference"): a test that takes it runs on both."""
    return request.param


@pytest.fixture
def run_once(form: str) -> Callable[[dict[str, Any], dict[int, RuleSet]], Episode]:
    """Validate a configuration mapping and simulate one iteration with the given per-HOSV rule sets
    (on both forms: a test that uses this runs once per form)."""

    def run(data: dict[str, Any], rule_sets: dict[int, RuleSet]) -> Episode:
        config: Config = build_config(data)
        return simulate(config, Truss(config.truss.triangles, config.truss.geometry), make_agents(config, rule_sets), form=form)

    return run
