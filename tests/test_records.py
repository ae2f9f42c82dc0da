"""The typed records are the interface between the simulation and storage."""

from truss_des.db import models
from truss_des.db.writer import FIRED_COLUMNS
from truss_des.sim.records import FiredRule, LocalState

# FiredRule field -> fired_rules column, where the names differ
RENAMED = {"order": "order_i", "time": "sim_time"}


def test_a_fired_rule_is_a_row_of_fired_rules_in_column_order():
    """The writer stores (run, iteration) + the record as is, so the field order must be the table's."""
    table = tuple(models.FiredRule.__table__.columns.keys())
    assert FIRED_COLUMNS == table
    assert tuple(RENAMED.get(name, name) for name in FiredRule._fields) == table[2:]


def test_a_fired_rule_exposes_its_matched_state():
    """`.state` gives the four detector fields back as a LocalState."""
    fired = FiredRule(1, 2, 3, 0, 1, 1, 0, 7, 0, True, 2, 0.5, -0.25, 0.25)
    assert fired.state == LocalState(0, 1, 1, 0)


def test_editing_a_rule_file_changes_the_run_fingerprint(tmp_path):
    """A sweep must not reuse runs made with an earlier version of a rule file."""
    from truss_des.config import build_config

    rules = tmp_path / "mine.toml"
    rules.write_text('[[rules]]\ncondition = "# # # #"\naction = 0\n', encoding="utf-8")
    config = build_config({"rules": {"rule_set": str(rules)}})
    before = config.fingerprint()
    rules.write_text('[[rules]]\ncondition = "# # # #"\naction = 3\n', encoding="utf-8")
    assert config.fingerprint() != before
    assert build_config({}).fingerprint() == build_config({}).fingerprint()
