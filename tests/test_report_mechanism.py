"""The mechanism tables of the reproduction study, from a real sweep stored with its full trace.

The views themselves are checked against the records in tests/test_db_mechanism_views.py; here the
report's aggregation is checked against the same views read directly, and the freezing table against
the runs' own ``frozen_at``.
"""

from __future__ import annotations

import pytest

from truss_des.db import loaders
from truss_des.report.mechanism import main, mechanism_text, penalty_table, _runs, frozen_table
from truss_des.sweep.grid import build_spec
from truss_des.sweep.sweep import run_sweep

SPEC = {"name": "mechanism-test", "seeds": 1, "root_seed": 0, "convergence": {"max_iterations": 15},
        "grid": {"hosv": [7], "rules.firing": ["every_step", "decision_point"], "learning.method": ["a", "c"],
                 "learning.zero_strength": ["uniform", "stay"]}}


@pytest.fixture(scope="module")
def db(tmp_path_factory):
    path = tmp_path_factory.mktemp("mechanism") / "mech.db"
    run_sweep(build_spec(SPEC), str(path), executor="local")
    return str(path)


def test_the_penalty_table_adds_up_the_view(db):
    runs = _runs(db)
    table = penalty_table(db, runs)
    view = loaders.load_view(db, "deadlock_penalty")
    assert table["deadlocks"].sum() == len(view)
    assert table["penalty"].sum() == pytest.approx(view["penalty"].sum())
    row = table[(table["rules.firing"] == "every_step") & (table["method"] == "c")].iloc[0]
    ids = runs[(runs["rules.firing"] == "every_step") & (runs["method"] == "c")]["id"]
    part = view[view["run_id"].isin(ids)]
    assert row["share_of_penalty_on_choices"] == pytest.approx(part["penalty_on_choices"].sum() / part["penalty"].sum())
    assert 0 <= row["share_of_penalty_on_choices"] < 1  # routine stays take a part of (c)'s penalty


def test_the_frozen_table_counts_the_runs_that_froze(db):
    runs = _runs(db)
    frozen = frozen_table(runs)
    assert frozen["runs"].sum() == len(runs) == 8
    assert frozen["frozen"].sum() == runs["frozen_at"].notna().sum()
    assert frozen.loc[frozen["learning.zero_strength"] == "stay", "frozen"].sum() > 0  # 'stay' with (a) freezes


def test_the_markdown_names_every_table_and_main_writes_it(db, tmp_path):
    text = mechanism_text(db)
    for heading in ("## Where the deadlock penalty lands", "## Saturation", "## Freezing"):
        assert heading in text
    out = tmp_path / "mechanism.md"
    assert main(["--db", db, "--out", str(out)]) == 0 and out.read_text(encoding="utf-8") == text


def test_a_missing_database_is_an_error_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "mechanism.md"
    assert main(["--db", str(tmp_path / "missing.db"), "--out", str(out)]) == 3
    assert not out.exists() and "error:" in capsys.readouterr().err
