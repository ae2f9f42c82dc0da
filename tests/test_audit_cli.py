"""`truss-des audit` through Typer's CliRunner: list, explain, JSON shape, plot, and clear failures."""

from __future__ import annotations

import json

import pytest
from test_audit_support import SCENARIOS, store_run, store_scenario, team
from typer.testing import CliRunner

from truss_des.audit import audit_iteration
from truss_des.audit.plot import save_timeline, timeline_figure
from truss_des.cli.main import app

BY_NAME = {s.name: s for s in SCENARIOS}


@pytest.fixture(scope="module")
def db(tmp_path_factory):
    """Run 1: kind (c) twice; run 2: kind (a); run 3: one completed iteration."""
    path = tmp_path_factory.mktemp("audit") / "cli.db"
    store_scenario(path, BY_NAME["c"], iterations=2)
    store_scenario(path, BY_NAME["a"])
    store_run(path, {"hosv": 3, "truss": {"triangles": 1}}, team("builder", "builder", "connector"))
    return path


def invoke(*args: str):
    return CliRunner().invoke(app, ["audit", *args], env={"COLUMNS": "200"})


def test_audit_of_an_iteration_prints_verdict_graph_timeline_and_rules(db):
    """The text output names the kind, the evidence, the cycles and each section."""
    result = invoke("--db", str(db), "--run", "1", "--iteration", "2")
    assert result.exit_code == 0, result.output
    out = result.output
    assert "verdict: (c) blocked by waiting HOSVs in a narrow space" in out
    assert "HOSV 2 cannot get through bay 0" in out
    assert "cycles: HOSV 0 → HOSV 2 → HOSV 0, HOSV 1 → HOSV 2 → HOSV 1" in out
    for section in ("wait-for graph at detection", "timeline:", "fired rules in order"):
        assert section in out


def test_json_output_has_the_documented_shape(db):
    """--format json: the keys of docs/audit.md, and exactly the library's to_json()."""
    result = invoke("--db", str(db), "--run", "1", "--iteration", "1", "--format", "json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data == json.loads(json.dumps(audit_iteration(db, 1, 1).to_json() | {}))
    assert data["schema"] == "truss-des/audit/1"
    assert set(data) == {"schema", "run", "iteration", "verdict", "wait_for", "timeline", "fired_rules", "choices",
                         "notes"}
    assert set(data["run"]) == {"id", "status", "method", "hosv", "seed", "firing", "deadlock_period", "iterations",
                                "zero_strength", "learner", "q_schedule"}
    assert (data["run"]["learner"], data["run"]["q_schedule"]) == ("profit-sharing", None)
    assert set(data["iteration"]) == {"number", "outcome", "steps", "fired_count", "beams_placed",
                                      "vertices_connected"}
    assert set(data["verdict"]) == {"kind", "title", "reason", "recorded_reason", "time", "detected_by", "consistent",
                                    "subkind", "subkind_text", "subkind_recorded", "faults"}
    assert set(data["wait_for"]) == {"nodes", "edges", "cycles", "cycles_truncated"}
    assert set(data["wait_for"]["nodes"][0]) == {"hosv", "place", "position", "location", "holding", "task",
                                                 "waiting_for", "target", "since", "waited", "blocked_by", "in_cycle"}
    assert set(data["wait_for"]["edges"][0]) == {"waiter", "holder", "waiting_for", "target", "since",
                                                 "holder_doing", "in_cycle"}
    assert data["wait_for"]["cycles"] == [[0, 2], [1, 2]]
    assert set(data["timeline"][0]) == {"hosv", "spans"}
    assert set(data["timeline"][0]["spans"][0]) == {"hosv", "start", "end", "duration", "action", "location",
                                                    "motion", "from_position", "to_position", "firings",
                                                    "first_order", "last_order"}
    assert set(data["fired_rules"][0]) == {"hosv", "order", "time", "state", "rule_id", "action", "performed",
                                           "position", "strength_before", "delta", "strength_after", "p_before",
                                           "p_after"}
    assert set(data["choices"][0]) == {"hosv", "state", "candidates"}
    assert set(data["choices"][0]["candidates"][0]) == {"rule_id", "condition", "action", "strength_before",
                                                        "strength_after", "p_before", "p_after", "fired"}
    assert (data["verdict"]["kind"], data["iteration"]["outcome"]) == ("c", "deadlock")


def test_listing_a_run_gives_its_deadlocks_and_the_distribution_of_kinds(db):
    """Without --iteration: one row per deadlock and the count per kind; JSON has the list shape."""
    text = invoke("--db", str(db), "--run", "1")
    assert text.exit_code == 0, text.output
    assert "deadlocks by kind" in text.output and "2 deadlocks" in text.output
    data = json.loads(invoke("--db", str(db), "--run", "1", "--format", "json").output)
    assert data["schema"] == "truss-des/audit-list/1"
    assert data["distribution"] == {"c": 2} and data["outcomes"] == {"deadlock": 2}
    assert [(d["iteration"], d["time"], d["kind"], d["involved"]) for d in data["deadlocks"]] == [
        (1, 6, "c", [0, 1, 2]), (2, 6, "c", [0, 1, 2])]
    assert set(data["deadlocks"][0]) == {"iteration", "time", "kind", "detected_by", "involved", "reason", "subkind"}


def test_kind_filter_and_last(db):
    """--kind filters the list (the distribution stays the run's); --last explains the last one."""
    none = json.loads(invoke("--db", str(db), "--run", "1", "--kind", "a", "--format", "json").output)
    assert none["deadlocks"] == [] and none["distribution"] == {"c": 2} and none["kind_filter"] == "a"
    last = json.loads(invoke("--db", str(db), "--run", "1", "--last", "--kind", "c", "--format", "json").output)
    assert (last["iteration"]["number"], last["verdict"]["kind"]) == (2, "c")


def test_plot_has_one_lane_per_hosv(db, tmp_path):
    """The Gantt chart has one lane (y tick) per HOSV, a marked deadlock moment, and is written to the file."""
    audit = audit_iteration(db, 1, 1)
    figure = timeline_figure(audit)
    axes = figure.axes[0]
    assert list(axes.get_yticks()) == [0, 1, 2]
    assert [t.get_text() for t in axes.get_yticklabels()] == ["HOSV 0", "HOSV 1", "HOSV 2"]
    assert any(list(line.get_xdata()) == [6, 6] for line in axes.get_lines())  # the deadlock at step 6
    path = tmp_path / "timeline.png"
    save_timeline(audit, path)
    assert path.stat().st_size > 1000 and path.read_bytes()[:4] == b"\x89PNG"


def test_plot_option_writes_the_file(db, tmp_path):
    """--plot FILE from the command line writes the chart next to the text output."""
    path = tmp_path / "a.svg"
    result = invoke("--db", str(db), "--run", "2", "--last", "--plot", str(path))
    assert result.exit_code == 0, result.output
    assert path.exists() and "<svg" in path.read_text(encoding="utf-8")[:500]


@pytest.mark.parametrize(("args", "code", "message"), [
    (["--run", "9"], 2, "no run 9 in this database; it holds 3 runs (ids 1–3)"),
    (["--run", "1", "--iteration", "7"], 2, "run 1 has no iteration 7; it has iterations 1–2"),
    (["--run", "3", "--iteration", "1"], 2, "iteration 1 of run 3 did not deadlock: it ended complete after"),
    (["--run", "3", "--last"], 2, "run 3 has no deadlock among its 1 stored iterations"),
    (["--run", "1", "--last", "--kind", "b"], 2, "run 1 has no deadlock of kind b"),
    (["--run", "1", "--iteration", "1", "--last"], 2, "give either --iteration or --last/--kind"),
    (["--run", "1", "--plot", "x.png"], 2, "--plot draws one iteration"),
])
def test_bad_requests_exit_2_with_a_clear_message(db, args, code, message):
    """Asking for something the database does not hold is a usage error with what is there instead."""
    result = invoke("--db", str(db), *args)
    assert result.exit_code == code, result.output
    assert message in " ".join(result.output.split())
    assert "Traceback" not in result.output


def test_missing_or_broken_database_exits_3(tmp_path):
    """A database that cannot be read is a database error (exit 3), and a missing file is not created."""
    missing = tmp_path / "nope.db"
    result = invoke("--db", str(missing), "--run", "1")
    assert result.exit_code == 3 and "no database at" in result.output
    assert not missing.exists()
    junk = tmp_path / "junk.db"
    junk.write_text("not a database", encoding="utf-8")
    result = invoke("--db", str(junk), "--run", "1")
    assert result.exit_code == 3 and "not a SQLite database" in result.output


def test_unknown_kind_is_a_usage_error(db):
    """--kind accepts a, b, c or other."""
    assert invoke("--db", str(db), "--run", "1", "--kind", "z").exit_code == 2
