"""Replay (issue 13): ``truss-des replay`` stores exactly the rows ``--trace full`` would have stored, and
``audit`` of a run stored without its trace gives the full run's audit.

Every check compares against the same run stored in full on a real database (SQLite files; the suite's
PostgreSQL server), row for row: several configurations, both firing modes, a frozen run, a run stored
by ``truss-des run`` and runs stored by a sweep's worker processes. A replay that does not reproduce the
stored run (a stored row changed by SQL, another fingerprint) is refused with exit code 3 and writes
nothing; so is an interrupted replay.
"""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest
from db_support import dump, pg_url  # noqa: F401 - pg_url is a fixture
from sqlalchemy import create_engine, text
from sweep_support import stored_runs, stored_trace, tiny_spec
from typer.testing import CliRunner

from truss_des.cli.main import app
from truss_des.config import build_config
from truss_des.db import compact_deadlocks as cd
from truss_des.db.store import open_store
from truss_des.replay import (
    Difference,
    ReplayMismatch,
    ReplayRequestError,
    first_difference,
    parse_iterations,
    replay_run,
)
from truss_des.runner import execute
from truss_des.sim.learner import learn
from truss_des.sweep import run_sweep
from truss_des.sweep.grid import build_spec

CONFIGS = {
    "every-step-e": {"hosv": 5, "seed": 2, "learning": {"method": "e"}, "convergence": {"max_iterations": 15}},
    "decision-point-c": {"hosv": 6, "seed": 1, "rules": {"firing": "decision_point"}, "learning": {"method": "c"},
                         "convergence": {"max_iterations": 25}},
    "choices-stock-empty-d": {"hosv": 5, "seed": 3, "convergence": {"max_iterations": 15},
                              "learning": {"method": "d", "sequence": "choices", "positive_on": "stock_empty"}},
    # an absorbing team: 'stay' with method (a) freezes within a few iterations (runs.frozen_at)
    "frozen-a": {"hosv": 5, "seed": 1, "learning": {"method": "a", "zero_strength": "stay"},
                 "convergence": {"max_iterations": 60}},
}
SMALL = CONFIGS["every-step-e"]


def _cli(*args: str):
    return CliRunner().invoke(app, list(args), env={"COLUMNS": "200"})


def _store(url, data: dict, trace: str = "full") -> int:
    with open_store(url, trace=trace) as store:
        return execute(build_config(data), store).run_id


def _sql(path, statement: str) -> None:
    connection = sqlite3.connect(path)
    try:
        with connection:
            connection.execute(statement)
    finally:
        connection.close()


def _count(url, sql: str) -> int:
    engine = create_engine(url)
    try:
        with engine.connect() as connection:
            return connection.execute(text(sql)).scalar()
    finally:
        engine.dispose()


# -- replay stores exactly what full stores ------------------------------------------------------------

@pytest.mark.parametrize("name", list(CONFIGS))
@pytest.mark.parametrize("level", ["iterations", "outcomes"])
def test_replay_stores_exactly_the_full_runs_rows_in_a_sqlite_file(tmp_path, name, level):
    full, lower = tmp_path / "full.db", tmp_path / "lower.db"
    _store(str(full), CONFIGS[name])
    _store(str(lower), CONFIGS[name], level)
    reference = dump(f"sqlite:///{full}")
    assert reference["fired_rules"] and dump(f"sqlite:///{lower}")["fired_rules"] == []
    result = _cli("replay", "--db", str(lower), "--run", "1")
    assert result.exit_code == 0, result.output
    assert "replayed iterations 1–" in result.output and "trace level is now full" in result.output
    assert dump(f"sqlite:///{lower}") == reference  # every table, every row, trace_level included
    if name == "frozen-a":
        assert reference["runs"][0][[c.name for c in _run_columns()].index("frozen_at")] is not None


def _run_columns():
    from db_support import VOLATILE

    from truss_des.db.models import Run

    return [c for c in Run.__table__.c if c.name not in VOLATILE["runs"]]


def test_a_run_stored_by_truss_des_run_replays_to_the_full_run(tmp_path):
    """Through the command line end to end: `run --trace iterations` (its background writer), then `replay`."""
    args = ["run", "--method", "c", "--hosv", "6", "--seed", "5", "--set", "convergence.max_iterations=20",
            "--set", "rules.firing=decision_point", "-q"]
    assert _cli(*args, "--db", str(tmp_path / "full.db")).exit_code == 0
    assert _cli(*args, "--trace", "iterations", "--db", str(tmp_path / "it.db")).exit_code == 0
    result = _cli("replay", "--db", str(tmp_path / "it.db"), "--run", "1", "-q")
    assert result.exit_code == 0, result.output
    assert dump(f"sqlite:///{tmp_path / 'it.db'}") == dump(f"sqlite:///{tmp_path / 'full.db'}")
    again = _cli("replay", "--db", str(tmp_path / "it.db"), "--run", "1")
    assert again.exit_code == 0 and "skipped iterations 1–20: their fired rules are stored already" in again.output
    assert "nothing to replay" in again.output


def test_runs_stored_by_a_sweeps_workers_replay_to_the_full_sweep(tmp_path):
    full_db, level_db = tmp_path / "full.db", tmp_path / "level.db"
    run_sweep(tiny_spec(), str(full_db), workers=2)
    spec = build_spec({"name": "tiny", "seeds": 2, "trace": "iterations", "convergence": {"max_iterations": 8},
                       "grid": {"learning.method": ["c", "e"], "hosv": [3, 4]}})
    run_sweep(spec, str(level_db), workers=2)
    assert stored_trace(level_db, "fired_rules") == []
    ids = [row["id"] for row in _rows(level_db, "SELECT id FROM runs ORDER BY id")]
    for run_id in ids:
        assert _cli("replay", "--db", str(level_db), "--run", str(run_id), "-q").exit_code == 0
    for table in ("iterations", "fired_rules", "deadlocks", "deadlock_waits", "rules"):
        assert stored_trace(level_db, table) == stored_trace(full_db, table), table
    assert {r["trace_level"] for r in stored_runs(level_db).values()} == {"full"}


def _rows(db, sql):
    engine = create_engine(f"sqlite:///{db}")
    try:
        with engine.connect() as connection:
            return [dict(row) for row in connection.execute(text(sql)).mappings()]
    finally:
        engine.dispose()


@pytest.mark.parametrize("name", ["every-step-e", "decision-point-c"])
def test_replay_on_postgresql_stores_the_full_runs_rows(pg_url, name):  # noqa: F811 - the fixture
    url = pg_url.render_as_string(hide_password=False)
    full = _store(url, CONFIGS[name])
    lower = _store(url, CONFIGS[name], "outcomes")
    result = _cli("replay", "--db", url, "--run", str(lower))
    assert result.exit_code == 0, result.output
    for table, order in (("iterations", "number"), ("fired_rules", "iteration, hosv, order_i"),
                         ("deadlocks", "iteration"), ("deadlock_waits", "iteration, hosv"), ("rules", "hosv, rule_id")):
        engine = create_engine(pg_url)
        try:
            with engine.connect() as connection:
                rows = {run: [tuple(r)[1:] for r in connection.execute(
                    text(f"SELECT * FROM {table} WHERE run_id = :r ORDER BY {order}"), {"r": run})]
                    for run in (full, lower)}
        finally:
            engine.dispose()
        assert rows[full] and rows[lower] == rows[full], table
    assert _count(pg_url, f"SELECT count(*) FROM runs WHERE trace_level = 'full' AND id = {lower}") == 1
    # and the audit of the replayed run reads its stored rows: no note
    audited = _cli("audit", "--db", url, "--run", str(lower), "--last", "--format", "json")
    assert audited.exit_code == 0 and json.loads(audited.output)["notes"] == []


# the compact trace's storage tables: their dictionary ids follow the order the rows were written in,
# which a replay in several ranges changes; what they hold is compared through the view fired_rules
STORAGE = ("fired_compact", "fired_rules_wide", "strength_values", "delta_values")


def logical(tables: dict[str, list[tuple]]) -> dict[str, list[tuple]]:
    """A dump without the compact trace's storage tables (the view fired_rules stays in it)."""
    return {name: rows for name, rows in tables.items() if name not in STORAGE}


# -- sub-ranges, skipping, stopping early ---------------------------------------------------------------

def test_a_sub_range_stores_only_its_iterations_and_simulates_no_further(tmp_path):
    full, lower = tmp_path / "full.db", tmp_path / "lower.db"
    _store(str(full), SMALL)
    _store(str(lower), SMALL, "iterations")
    _sql(lower, "UPDATE iterations SET steps = steps + 1 WHERE number = 12")  # beyond the range: never simulated
    result = replay_run(str(lower), 1, parse_iterations("3-5"))
    assert (result.replayed, result.skipped, result.simulated) == ((3, 4, 5), (), 5)
    assert result.trace_level == "iterations"  # iterations 1-2 and 6-15 still have no fired rules
    reference, got = dump(f"sqlite:///{full}"), dump(f"sqlite:///{lower}")
    assert got["fired_rules"] == [row for row in reference["fired_rules"] if 3 <= row[1] <= 5]
    assert got["fired_rules"]
    _sql(lower, "UPDATE iterations SET steps = steps - 1 WHERE number = 12")
    result = _cli("replay", "--db", str(lower), "--run", "1", "--iterations", "1-15")
    assert result.exit_code == 0, result.output
    assert "skipped iterations 3–5: their fired rules are stored already" in result.output
    assert "replayed iterations 1–2, 6–15" in result.output
    assert logical(dump(f"sqlite:///{lower}")) == logical(reference)


def test_a_single_iteration_and_the_last_one(tmp_path):
    lower = tmp_path / "lower.db"
    _store(str(lower), SMALL, "iterations")
    records, _ = learn(build_config(SMALL))
    assert replay_run(str(lower), 1, (7, 7)).fired_rows == records[6].fired_count
    assert _count(f"sqlite:///{lower}", "SELECT count(*) FROM fired_rules WHERE iteration <> 7") == 0


def test_the_trace_level_becomes_full_when_the_last_lacking_iterations_are_replayed_in_another_range(tmp_path):
    """The replay's transaction looks up only the iterations that lacked their fired rules when it read the run
    (replayed.lacking_trace): a range that leaves some lacking keeps the level, the range that fills them sets it."""
    from truss_des.db.replayed import lacking_trace

    lower = tmp_path / "lower.db"
    _store(str(lower), SMALL, "iterations")
    level = "SELECT count(*) FROM runs WHERE id = 1 AND trace_level = 'full'"
    assert replay_run(str(lower), 1, (1, 9)).trace_level == "iterations"
    assert _count(f"sqlite:///{lower}", level) == 0
    engine = create_engine(f"sqlite:///{lower}")
    try:
        with engine.connect() as connection:
            assert lacking_trace(connection, 1, list(range(1, 16))) == list(range(10, 16))
    finally:
        engine.dispose()
    assert replay_run(str(lower), 1, (10, 15)).trace_level == "full"
    assert _count(f"sqlite:///{lower}", level) == 1


# -- refusals ----------------------------------------------------------------------------------------

def test_a_run_whose_stored_steps_differ_is_refused_with_exit_3_and_nothing_written(tmp_path):
    lower = tmp_path / "lower.db"
    _store(str(lower), SMALL, "iterations")
    _sql(lower, "UPDATE iterations SET steps = steps + 3 WHERE run_id = 1 AND number = 4")
    _sql(lower, "PRAGMA journal_mode = DELETE")
    before, image = dump(f"sqlite:///{lower}"), lower.read_bytes()
    steps = before["iterations"][3][3]
    result = _cli("replay", "--db", str(lower), "--run", "1", "--iterations", "6-9")
    assert result.exit_code == 3, result.output
    message = " ".join(result.output.split())
    assert f"run 1 does not replay: iteration 4: steps stored {steps}, re-simulated {steps - 3}" in message
    assert "Nothing was written" in message and "it was stored by this version" in message
    assert "Traceback" not in result.output
    assert lower.read_bytes() == image and dump(f"sqlite:///{lower}") == before
    # the audit of an iteration after it cannot replay either (exit 3), and says why
    deadlocked = [row[1] for row in before["iterations"] if row[2] == "deadlock" and row[1] > 4]
    audited = _cli("audit", "--db", str(lower), "--run", "1", "--iteration", str(deadlocked[0]))
    assert audited.exit_code == 3 and "iteration 4: steps stored" in " ".join(audited.output.split())
    # a range before the changed iteration needs no simulation of it: it replays
    assert _cli("replay", "--db", str(lower), "--run", "1", "--iterations", "1-3").exit_code == 0


def _shift_since(db, number: int, by: int) -> None:
    """``since`` of every waiting HOSV of deadlock ``number`` changed by ``by``, in the stored codes (the view
    deadlock_waits cannot be written; truss_des/db/compact_deadlocks.py)."""
    one = 1 << cd.SINCE_SHIFT
    for slot in cd.WAIT_SLOTS:
        _sql(db, f"UPDATE deadlock_snapshots SET {slot} = {slot} + {by * one} WHERE iteration = {number} "
                 f"AND (({slot} >> {cd.SINCE_SHIFT}) & {(1 << cd.SINCE_BITS) - 1}) > 0")
    assert _count(f"sqlite:///{db}", "SELECT count(*) FROM deadlocks_wide") == 0  # nothing there to change


def test_another_deadlock_row_or_fingerprint_is_refused(tmp_path):
    lower = tmp_path / "lower.db"
    _store(str(lower), SMALL, "iterations")
    number = _count(f"sqlite:///{lower}", "SELECT min(iteration) FROM deadlocks")
    _shift_since(lower, number, +1)
    with pytest.raises(ReplayMismatch, match=f"iteration {number}: wait of HOSV \\d: since stored"):
        replay_run(str(lower), 1)
    _shift_since(lower, number, -1)
    _sql(lower, "UPDATE runs SET config_fingerprint = '0123456789abcdef'")
    result = _cli("replay", "--db", str(lower), "--run", "1")
    assert result.exit_code == 3
    assert "another model revision or with a rule file that changed" in " ".join(result.output.split())
    assert _count(f"sqlite:///{lower}", "SELECT count(*) FROM fired_rules") == 0


def test_a_relative_rule_file_not_found_from_here_is_named_not_blamed_on_the_model(tmp_path, monkeypatch):
    """A run made with ``rules.rule_set=rules/mine.toml`` replays from the directory it was made in; from
    another one the message names the missing file and what to do (exit 3, nothing written)."""
    made_in = tmp_path / "made-in"
    (made_in / "rules").mkdir(parents=True)
    (made_in / "rules" / "mine.toml").write_text(
        (Path(__file__).resolve().parents[1] / "truss_des" / "rulesets" / "paper.toml").read_text())
    monkeypatch.chdir(made_in)
    db = tmp_path / "lower.db"
    _store(str(db), {**SMALL, "rules": {"rule_set": "rules/mine.toml"}}, "iterations")
    monkeypatch.chdir(tmp_path)
    result = _cli("replay", "--db", str(db), "--run", "1")
    message = " ".join(result.output.split())
    assert result.exit_code == 3 and "its rule file 'rules/mine.toml' is not found from" in message
    assert "run this command from the directory the run was made in" in message and "fingerprint" not in message
    assert _count(f"sqlite:///{db}", "SELECT count(*) FROM fired_rules") == 0
    monkeypatch.chdir(made_in)
    assert _cli("replay", "--db", str(db), "--run", "1").exit_code == 0
    assert _count(f"sqlite:///{db}", "SELECT count(*) FROM fired_rules") > 0


@pytest.mark.parametrize("args, message", [
    (["--run", "9"], "no run 9 in this database; it holds 1 run (ids 1–1)"),
    (["--run", "1", "--iterations", "3-99"], "run 1 has iterations 1–15 (status complete); --iterations 3-99 goes beyond"),
    (["--run", "1", "--iterations", "5-2"], "--iterations: expected A-B"),
    (["--run", "1", "--iterations", "0-2"], "--iterations: expected A-B"),
    (["--run", "1", "--iterations", "x"], "got 'x'"),
])
def test_bad_requests_are_usage_errors(tmp_path, args, message):
    lower = tmp_path / "lower.db"
    _store(str(lower), SMALL, "iterations")
    result = _cli("replay", "--db", str(lower), *args)
    assert result.exit_code == 2, result.output
    assert message in " ".join(result.output.split()) and "Traceback" not in result.output
    assert _count(f"sqlite:///{lower}", "SELECT count(*) FROM fired_rules") == 0


def test_a_running_run_is_refused_and_an_interrupted_one_replays(tmp_path):
    lower = tmp_path / "lower.db"
    _store(str(lower), SMALL, "iterations")
    _sql(lower, "UPDATE runs SET status = 'running'")
    result = _cli("replay", "--db", str(lower), "--run", "1")
    assert result.exit_code == 2 and "run 1 is 'running'" in result.output
    # an interrupted run (its stored iterations are whole): replayed up to its last stored iteration
    for table in ("deadlock_waits_wide", "deadlocks_wide", "deadlock_snapshots"):  # deadlocks' stored tables
        _sql(lower, f"DELETE FROM {table} WHERE iteration > 9")
    _sql(lower, "DELETE FROM iterations WHERE number > 9")
    _sql(lower, "UPDATE runs SET status = 'interrupted', iterations = 9")
    result = replay_run(str(lower), 1)
    assert result.replayed == tuple(range(1, 10)) and result.trace_level == "full"
    with pytest.raises(ReplayRequestError, match="iterations 1–9"):
        replay_run(str(lower), 1, (1, 10))


def test_a_missing_database_is_exit_3(tmp_path):
    result = _cli("replay", "--db", str(tmp_path / "missing.db"), "--run", "1")
    assert result.exit_code == 3 and "no database at" in result.output
    assert not (tmp_path / "missing.db").exists()


# -- interruptions leave nothing half-written ---------------------------------------------------------

class _StopAt:
    """A stopper whose stop request comes while iteration ``number`` is simulated."""

    def __init__(self, number: int) -> None:
        self.number, self.seen = number, 0

    def raise_if_requested(self) -> None:
        self.seen += 1
        if self.seen == self.number:
            raise KeyboardInterrupt


@pytest.mark.parametrize("background, phase", [(True, "simulating"), (False, "simulating"), (False, "writing")],
                         ids=["background-writer", "in-process-simulating", "in-process-writing"])
def test_an_interrupted_replay_writes_nothing(tmp_path, monkeypatch, background, phase):
    """Ctrl-C while simulating (with the background writer: after it was handed batches to write) or while
    writing (in process: after the first rows went into the transaction) leaves the database as it was."""
    lower = tmp_path / "lower.db"
    _store(str(lower), SMALL, "outcomes")
    before = dump(f"sqlite:///{lower}")
    handed = []

    def progress(now: str, done: int, total: int) -> None:
        handed.append(now)
        if now == phase == "writing" and done > 0:
            raise KeyboardInterrupt

    monkeypatch.setattr("truss_des.replay.BATCH_ROWS", 500)  # a batch every iteration or two: some are handed over
    with pytest.raises(KeyboardInterrupt):
        replay_run(str(lower), 1, progress=progress, background=background,
                   stop=_StopAt(12) if phase == "simulating" else None)
    assert handed.count("simulating") == (11 if phase == "simulating" else 15)
    assert dump(f"sqlite:///{lower}") == before


def test_the_in_process_writer_stores_the_same_rows(tmp_path):
    full, lower = tmp_path / "full.db", tmp_path / "lower.db"
    _store(str(full), CONFIGS["decision-point-c"])
    _store(str(lower), CONFIGS["decision-point-c"], "outcomes")
    result = replay_run(str(lower), 1, background=False)
    assert result.trace_level == "full" and result.deadlock_rows == len(dump(f"sqlite:///{full}")["deadlocks"]) > 0
    assert dump(f"sqlite:///{lower}") == dump(f"sqlite:///{full}")


# -- the audit replays on the fly -----------------------------------------------------------------------

NOTE = "trace not stored; replayed from the configuration and seed"


def _without_note(output: str) -> str:
    return output.replace(f"note: {NOTE}\n", "")


@pytest.mark.parametrize("name", ["every-step-e", "decision-point-c"])
@pytest.mark.parametrize("level", ["iterations", "outcomes"])
def test_audit_of_a_run_stored_without_its_trace_equals_the_full_runs_audit(tmp_path, name, level):
    full, lower = tmp_path / "full.db", tmp_path / "lower.db"
    _store(str(full), CONFIGS[name])
    _store(str(lower), CONFIGS[name], level)
    _sql(lower, "PRAGMA journal_mode = DELETE")
    image = lower.read_bytes()
    deadlocked = [row[1] for row in dump(f"sqlite:///{full}")["iterations"] if row[2] == "deadlock"]
    assert len(deadlocked) >= 2
    for args in (["--iteration", str(deadlocked[0])], ["--iteration", str(deadlocked[-2])], ["--last"], []):
        reference = _cli("audit", "--db", str(full), "--run", "1", *args, "--format", "json")
        got = _cli("audit", "--db", str(lower), "--run", "1", *args, "--format", "json")
        assert reference.exit_code == got.exit_code == 0, got.output
        a, b = json.loads(reference.output), json.loads(got.output)
        replayed = bool(args) or level == "outcomes"  # the deadlock list of an `iterations` run is stored
        assert b.pop("notes") == ([NOTE] if replayed else []) and a.pop("notes") == []
        assert a == b, args
        text_full = _cli("audit", "--db", str(full), "--run", "1", *args).output
        text_lower = _cli("audit", "--db", str(lower), "--run", "1", *args).output
        assert (f"note: {NOTE}" in text_lower) == replayed
        assert _without_note(text_lower) == text_full, args
    assert lower.read_bytes() == image  # the audit opened it read-only and wrote nothing


# -- the pure parts ----------------------------------------------------------------------------------

def test_parse_iterations():
    assert parse_iterations(None) is None
    assert parse_iterations("3-7") == (3, 7) and parse_iterations("12") == (12, 12) and parse_iterations(" 2-2 ") == (2, 2)
    for bad in ("", "-", "3-", "a-b", "1-2-3", "0", "7-3", "1.5", "-4"):
        with pytest.raises(ReplayRequestError, match="--iterations: expected"):
            parse_iterations(bad)


def test_first_difference_names_the_first_differing_column_and_tolerates_old_nulls():
    columns = ("run_id", "number", "outcome", "steps", "deadlock_subkind")
    assert first_difference(columns, (1, 4, "deadlock", 40, None), (1, 4, "deadlock", 40, "a_all")) is None
    assert first_difference(columns, (1, 4, "deadlock", 40, "b_all"), (1, 4, "deadlock", 40, "a_all")) == (
        "deadlock_subkind", "b_all", "a_all")
    assert first_difference(columns, (1, 4, "complete", 41, None), (1, 4, "deadlock", 40, None)) == (
        "outcome", "complete", "deadlock")
    assert str(Difference(4, "steps", 41, 40)) == "iteration 4: steps stored 41, re-simulated 40"
