"""Roulette selection (section 2.1): among the matching rules, probability proportional to strength.

Frequency checks draw many times from a fixed seed and allow 4 binomial standard deviations,
sqrt(N p (1 - p)), around the expected count N p: a correct roulette fails them with probability
below 1e-4 per count, and the seed makes the outcome fixed anyway.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from truss_des.sim.agent import Agent
from truss_des.sim.rules import Rule, RuleSet, state_index

AT_JEM = state_index(0, 0, 1, 0)  # previous action stay, at the JEM, beams remain, not connected
IN_SPACE = state_index(1, 3, 1, 0)
DRAWS = 20_000


def agent(strengths: list[float], *, seed: int = 1, zero_strength: str = "uniform", extra=()) -> Agent:
    """An agent whose rules all match AT_JEM ("0 0 1 #", actions cycling 0..3), plus ``extra`` rules."""
    rules = [Rule((0, 0, 1, None), k % 4, s) for k, s in enumerate(strengths)] + list(extra)
    return Agent(0, RuleSet("roulette", tuple(rules)), 0.5, np.random.Generator(np.random.PCG64(seed)),
                 zero_strength)


def counts(chooser: Agent, state: int = AT_JEM, draws: int = DRAWS) -> dict[int | None, int]:
    result: dict[int | None, int] = {}
    for _ in range(draws):
        rule = chooser.choose(state)
        result[rule] = result.get(rule, 0) + 1
    return result


def counts_list(chooser: Agent, draws: int = 500) -> list[int | None]:
    return [chooser.choose(AT_JEM) for _ in range(draws)]


def assert_binomial(observed: int, n: int, p: float) -> None:
    sd = math.sqrt(n * p * (1 - p))
    assert abs(observed - n * p) <= 4 * sd, f"{observed} draws, expected {n * p:.0f} +- {4 * sd:.0f}"


@pytest.mark.parametrize("strengths", [[0.1, 0.3, 0.6], [0.5, 0.5], [0.9, 0.05, 0.05, 0.2], [1.0, 0.01]])
def test_selection_frequencies_match_strengths(strengths):
    """Each matching rule is drawn with frequency strength / total, within 4 binomial SDs."""
    observed = counts(agent(strengths, seed=12345))
    total = sum(strengths)
    assert set(observed) <= set(range(len(strengths)))
    for rule, strength in enumerate(strengths):
        assert_binomial(observed.get(rule, 0), DRAWS, strength / total)


def test_selection_follows_the_agents_own_stream_exactly():
    """Draw k picks the rule whose cumulative strength interval holds u_k * total, u_k from the agent's PCG64."""
    strengths = [0.2, 0.5, 0.3]
    chooser = agent(strengths, seed=99)
    uniforms = np.random.Generator(np.random.PCG64(99)).random(5000)  # crosses the agent's 4096-draw block
    cumulative = np.cumsum(strengths)
    expected = [int(np.searchsorted(cumulative, u * cumulative[-1], side="right")) for u in uniforms]
    assert [chooser.choose(AT_JEM) for _ in range(5000)] == expected


def test_zero_strength_rules_are_never_chosen_when_another_is_positive():
    """Rules at strength 0 are never drawn while some matching rule has positive strength."""
    observed = counts(agent([0.0, 0.4, 0.0, 0.0], seed=3), draws=5000)
    assert observed == {1: 5000}


def test_zero_strength_rule_last_in_the_list_is_never_chosen():
    """A zero-strength rule after the positive ones is not reached by the end-of-wheel fallback."""
    observed = counts(agent([0.7, 0.3, 0.0], seed=4), draws=5000)
    assert 2 not in observed


def test_non_matching_rules_are_never_chosen():
    """A strong rule whose condition does not match the state takes no part in the draw."""
    chooser = agent([0.1, 0.1], seed=5, extra=[Rule((1, 3, None, None), 1, 1.0)])
    assert set(counts(chooser, draws=2000)) == {0, 1}
    assert set(counts(chooser, state=IN_SPACE, draws=200)) == {2}


def test_all_zero_strengths_are_drawn_uniformly_under_uniform():
    """With every matching rule at 0 and zero_strength='uniform', each rule is drawn with probability 1/k."""
    observed = counts(agent([0.0, 0.0, 0.0, 0.0], seed=7))
    for rule in range(4):
        assert_binomial(observed.get(rule, 0), DRAWS, 0.25)


def test_all_zero_strengths_choose_nothing_under_stay():
    """With every matching rule at 0 and zero_strength='stay', no rule fires (the HOSV stays)."""
    assert counts(agent([0.0, 0.0, 0.0], seed=7, zero_strength="stay"), draws=500) == {None: 500}


@pytest.mark.parametrize(("zero_strength", "expected"), [("uniform", {0: 100}), ("stay", {None: 100})])
def test_single_zero_strength_candidate_follows_zero_strength_setting(zero_strength, expected):
    """A lone matching rule at strength 0 fires under 'uniform' and does not under 'stay'."""
    assert counts(agent([0.0], zero_strength=zero_strength), draws=100) == expected


def test_no_matching_rule_chooses_nothing():
    """A state no rule matches gives None (the HOSV stays without firing a rule)."""
    assert agent([0.5, 0.5]).choose(IN_SPACE) is None


def test_selection_reads_current_strengths():
    """After strengths change (learning), the next draws follow the new strengths."""
    chooser = agent([0.5, 0.5], seed=8)
    chooser.strengths[0] = 0.0
    assert counts(chooser, draws=1000) == {1: 1000}


def test_global_random_state_does_not_affect_selection():
    """Reseeding numpy's and Python's global generators does not change an agent's draws."""
    import random

    np.random.seed(1)
    random.seed(1)
    first = counts_list(agent([0.3, 0.3, 0.4], seed=11))
    np.random.seed(2)
    random.seed(2)
    second = counts_list(agent([0.3, 0.3, 0.4], seed=11))
    assert first == second
