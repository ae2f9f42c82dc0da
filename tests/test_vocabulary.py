"""The model's vocabulary is spelled once (truss_des.vocabulary); everything that names a code derives from it."""

import typing

import pytest

from truss_des import config as config_module
from truss_des import vocabulary as v
from truss_des.config import Config, ConvergenceConfig, build_config
from truss_des.db import models, store
from truss_des.sim import hosv, learning
from truss_des.sim.learner import Convergence, LearningRun, first_convergence
from truss_des.sim.records import SUMMARY_COLUMNS, Outcome, RunSummary, summary_columns
from truss_des.sim.rules import complete_rule_set, condition_matches, parse_condition, rule_set_from_mapping


def test_codes_are_the_papers():
    """Section 3.4's numbering; the stored traces depend on it."""
    assert [(a.name, a.value) for a in v.Action] == [("STAY", 0), ("BRING_BEAM", 1), ("GO_CONNECT", 2),
                                                      ("GO_BACK", 3)]
    assert [(loc.name, loc.value) for loc in v.Location] == [("JEM", 0), ("CONSTRUCTION", 1), ("CONNECTING", 2),
                                                             ("SPACE", 3)]
    assert [t.value for t in v.Task] == [1, 2, 3] and [t.label for t in v.Task] == ["build", "connect", "return"]
    assert v.OUTCOMES == ("complete", "deadlock", "step_cap")
    assert v.DEADLOCK_KINDS == ("a", "b", "c", "other")
    assert v.METHODS == ("a", "b", "c", "d", "e")


def test_the_hot_loop_binds_plain_ints():
    """IntEnum members are slow to look up and compare, and one in a trace would change its repr."""
    for name in ("STAY", "BRING_BEAM", "GO_CONNECT", "GO_BACK", "BUILD", "CONNECT", "RETURN", "JEM",
                 "CONSTRUCTION", "CONNECTING", "SPACE"):
        assert type(getattr(hosv, name)) is int, name
    assert hosv.TASK_NAMES == {1: "build", 2: "connect", 3: "return"}


def test_a_trace_and_its_deadlock_hold_no_enum_members():
    config = build_config({"hosv": 5, "seed": 1, "convergence": {"max_iterations": 15}})
    for record in LearningRun(config):
        for column in record.fired_columns:
            assert {type(value) for value in column} <= {int, float, bool, type(None)}
        if record.deadlock is not None:
            for wait in record.deadlock.waits:
                assert type(wait.location) is int
                assert wait.waiting_for is None or type(wait.waiting_for) is str


def test_configuration_and_schema_derive_from_the_vocabulary():
    assert typing.get_args(config_module.Method) == v.METHODS
    assert learning.DEADLOCK_METHODS == v.METHODS
    assert models.OUTCOMES == v.OUTCOMES and models.DEADLOCK_KINDS == v.DEADLOCK_KINDS
    assert [rule.action for rule in complete_rule_set().rules[:4]] == list(v.ACTION_CODES)
    assert all(type(rule.action) is int for rule in complete_rule_set().rules)
    with pytest.raises(config_module.ConfigError, match="must be 0, 1, 2 or 3"):
        rule_set_from_mapping({"rules": [{"condition": "# # # #", "action": 4}]}, "bad")


def test_the_run_summary_columns_are_the_tables():
    columns = tuple(models.Run.__table__.columns.keys())
    assert columns[-len(SUMMARY_COLUMNS):] == SUMMARY_COLUMNS
    summary = RunSummary(True, 10, 9, 30.0, 28, 8, {"a": 1, "c": 2}, 0)
    assert summary_columns(summary) == {
        "converged": True, "iterations": 10, "convergence_iteration": 9, "learned_steps": 30.0, "best_steps": 28,
        "completed_iterations": 8, "deadlocks": 3, "deadlocks_a": 1, "deadlocks_b": 0, "deadlocks_c": 2,
        "deadlocks_other": 0, "step_caps": 0, "frozen_at": None, "impossible_at": None,
        "impossible_reason": None}
    assert store.summary_columns is summary_columns


def test_one_fingerprint_for_configurations_and_sweeps():
    assert store.fingerprint is config_module.fingerprint
    config = Config()
    assert config.fingerprint() == config_module.fingerprint(config.identity())
    neutral = {name for _, name, _ in config_module.FINGERPRINT_NEUTRAL_DEFAULTS}
    shown = {name for section in config.identity()["config"].values() if isinstance(section, dict) for name in section}
    assert not neutral & shown  # at their neutral defaults, the fields added since revision 3 are left out


def test_post_hoc_convergence_is_the_simulations_own():
    """The report re-decides convergence with the learner's Convergence, so a stored run re-decided
    under its own criterion gives back what the run recorded."""
    window = ConvergenceConfig.model_fields["window"].default
    tolerance = ConvergenceConfig.model_fields["tolerance"].default
    config = build_config({"hosv": 5, "seed": 3, "learning": {"method": "c"}, "rules": {"firing": "decision_point"},
                           "convergence": {"max_iterations": 50}})
    run = LearningRun(config)
    records = list(run)
    summary = run.summary()
    assert summary.converged  # converges at iteration 9: a real case, not (None, None) == (None, None)
    at, learned = first_convergence([r.outcome.value for r in records], [r.steps for r in records], window, tolerance)
    assert (at, learned) == (summary.convergence_iteration, summary.learned_steps)
    convergence = Convergence(2, 0.0)
    assert not convergence.add(Outcome.COMPLETE, 10) and convergence.add(Outcome.COMPLETE, 10)


def test_the_audit_matches_rules_as_the_simulation_does():
    condition = parse_condition("1 # 0 #", "test")
    assert condition_matches(condition, (1, 3, 0, 1)) and not condition_matches(condition, (1, 3, 1, 1))
