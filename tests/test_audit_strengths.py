"""What an iteration's strength update does to the next iteration's roulette, reconstructed from the trace."""

from __future__ import annotations


import pytest
from test_audit_support import deadlock_config, store_run, team

from truss_des.audit import audit_iteration, list_deadlocks
from truss_des.audit.explain import roulette
from truss_des.config import build_config
from truss_des.sim.learner import LearningRun

from conftest import ROLES, make_rule_set


def test_roulette_is_proportional_to_strength():
    """Section 2.1: probability proportional to strength among the matching rules."""
    assert roulette([0.5, 0.25, 0.25]) == [0.5, 0.25, 0.25]
    assert roulette([1.0]) == [1.0]


def test_roulette_with_every_strength_zero_follows_the_configured_choice():
    """All-zero strengths: 'uniform' picks any of them, 'stay' fires none (learning.zero_strength)."""
    assert roulette([0.0, 0.0], "uniform") == [0.5, 0.5]
    assert roulette([0.0, 0.0], "stay") == [0.0, 0.0]


def hesitant_builders() -> dict:
    """Builders with a weak alternative at the JEM: 'go back to the JEM' (not performed there: a stay)."""
    rules = [("0 0 1 #", 3), *ROLES["builder"]]
    return {k: make_rule_set("hesitant", rules, [0.1] + [0.5] * len(ROLES["builder"])) for k in (0, 1)}


@pytest.fixture(scope="module")
def hesitant(tmp_path_factory):
    db = tmp_path_factory.mktemp("audit") / "hesitant.db"
    data = deadlock_config(2, method="a", R=0.2)
    return db, store_run(db, data, hesitant_builders(), iterations=4), data


def test_probabilities_before_and_after_the_update(hesitant):
    """At the JEM the choice is between 'bring' (0.5) and 'back' (0.1): P = s / sum, before and after the update."""
    db, run_id, _ = hesitant
    audit = audit_iteration(db, run_id, 1)
    choice = next(c for c in audit.choices if c.hosv == 0 and c.state == "0 0 1 0")
    assert choice.is_choice
    by_rule = {c.rule_id: c for c in choice.candidates}
    assert sum(c.p_before for c in choice.candidates) == pytest.approx(1.0)
    assert sum(c.p_after for c in choice.candidates) == pytest.approx(1.0)
    for c in choice.candidates:
        total_before = sum(k.strength_before for k in choice.candidates)
        total_after = sum(k.strength_after for k in choice.candidates)
        assert c.p_before == pytest.approx(c.strength_before / total_before)
        assert c.p_after == pytest.approx(c.strength_after / total_after)
    fired = [c for c in choice.candidates if c.fired]
    assert fired and all(c.strength_after < c.strength_before for c in fired)  # method (a) penalises every firing
    assert {by_rule[0].strength_before, by_rule[1].strength_before} == {0.1, 0.5}
    first = next(f for f in audit.firings if f.hosv == 0 and f.order == 1)
    assert first.p_before == pytest.approx(by_rule[first.rule_id].p_before)


def test_next_iteration_starts_from_the_strengths_the_audit_predicts(hesitant):
    """Every candidate's 'after' in iteration k is exactly its 'before' in iteration k + 1 (fired or not)."""
    db, run_id, _ = hesitant
    for k in (1, 2, 3):
        now, later = audit_iteration(db, run_id, k), audit_iteration(db, run_id, k + 1)
        after = {(c.hosv, k2.rule_id): k2.strength_after for c in now.choices for k2 in c.candidates}
        before = {(c.hosv, k2.rule_id): k2.strength_before for c in later.choices for k2 in c.candidates}
        shared = after.keys() & before.keys()
        assert shared
        assert {key: before[key] for key in shared} == pytest.approx({key: after[key] for key in shared})


def test_reconstructed_strengths_match_the_simulation(tmp_path):
    """A real learning run: the audit's strengths equal the in-memory agents' strengths (read backwards
    from the compact trace, a span of iterations at a time)."""
    data = {"hosv": 5, "learning": {"method": "e"}, "seed": 3, "convergence": {"max_iterations": 25}}
    db = tmp_path / "real.db"
    run_id = store_run(db, data, {}, iterations=25)
    deadlocks = list_deadlocks(db, run_id).deadlocks
    assert deadlocks
    number = deadlocks[-1].iteration
    learner = LearningRun(build_config(data))
    for _ in range(number - 1):
        learner.step()
    truth = {(a.id, r): s for a in learner.agents for r, s in enumerate(a.strengths)}
    audit = audit_iteration(db, run_id, number)
    for choice in audit.choices:
        for c in choice.candidates:
            assert c.strength_before == truth[(choice.hosv, c.rule_id)]  # exactly: the trace stores doubles exactly
    alternatives = [c for ch in audit.choices for c in ch.candidates if not c.fired]
    assert alternatives  # the check covers rules that did not fire in the audited iteration


def test_a_run_without_a_rule_table_is_audited_without_probabilities(tmp_path):
    """A run that never finished has no rules rows: the audit says so instead of guessing."""
    db = tmp_path / "x.db"
    from truss_des.db.store import open_store

    run = LearningRun(build_config(deadlock_config(2)), team("builder", "builder"))
    with open_store(db) as store:
        run_id = store.begin_run(run.config)
        store.add_iteration(run_id, run.step())
    audit = audit_iteration(db, run_id, 1)
    assert audit.verdict.kind == "a" and audit.run.status == "running"
    assert all(f.p_before is None for f in audit.firings) and audit.choices == ()
    assert "no stored rule table" in audit.notes[0]
