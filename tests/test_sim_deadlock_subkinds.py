"""Each deadlock sub-kind, built on purpose by a scripted team, classified, stored in SQLite and audited.

Geometry as in ``tests/test_sim_deadlocks.py``: one Warren triangle (beams 0, 1 in bay 0, beam 2 in
bay 1; vertex k in bay k), bays at cells 2, 3, 4, deadlock period 5. Two roles beyond ``ROLES``:

* ``quitter``: a connector that goes home as soon as it finds its vertex not connected, and stays
  at the JEM afterwards;
* ``dawdler``: takes a beam and stops in open space on the way (every-step firing only: in
  decision-point mode a trip is one firing, so nobody stops half way).

The sub-kinds and the teams that make them:

* ``all_hold`` (a): two builders hold beams 0 and 1, nobody connects;
* ``all_connect`` (b): two connectors wait at vertices 0 and 1;
* ``jam`` (c), bay capacity 1: quitters 0 and 1 head for vertices 0 and 1, connector 2 for vertex 2
  (all three are claimed at step 0). Quitter 1 finds vertex 1 unconnected in bay 1 and turns home,
  but bay 0 is taken by connector 2, who wants bay 1, which quitter 1 holds: a cycle of passage waits;
* ``waiting_bay`` (c), capacity 2: two holders fill bay 0, the connector cannot get in (Fig. 7c);
* ``idle_bay`` (c), capacity 3: three HOSVs that finished vertex 0 stay in bay 0, a connector bound
  for vertex 1 cannot pass;
* ``b_one_holder`` (other): a builder holds beam 0, connectors wait at vertices 0 and 1 for beams 1
  and 2, which nobody brings: Fig. 7b with one stranded holder;
* ``late_arrival`` (other): a dawdler takes beam 0 and stops in space; the connector at vertex 0
  waits for it (HOSV 0 claims beam 0, so it is on its way) until the period expires;
* ``no_beam_coming`` (other): two connectors wait, the third HOSV stays at the JEM;
* ``no_connector`` (other): two builders hold beams 0 and 1, the third HOSV stays at the JEM.
"""

from __future__ import annotations

import json
import sqlite3

import pytest
from conftest import ROLES, make_rule_set
from test_audit_support import deadlock_config, store_run
from typer.testing import CliRunner

from truss_des.audit import audit_iteration
from truss_des.cli.main import app
from truss_des.sim.deadlock import subclassify
from truss_des.sim.records import SUBKIND_KIND, SUBKIND_TEXT, DeadlockKind, DeadlockSubkind, HosvWait, Outcome

EXTRA_ROLES = {
    "quitter": [("# 0 1 #", 2), ("# 0 0 #", 2), ("2 3 # #", 2), ("# 2 # 0", 3), ("# 2 # 1", 2), ("3 3 # #", 3),
                ("3 0 # #", 0)],
    "dawdler": [("# 0 1 #", 1), ("1 3 # #", 0), ("0 3 # #", 0)],
}
BOTH = ("every_step", "decision_point")

# sub-kind, roles, bay capacity, firing modes
CASES = [
    (DeadlockSubkind.ALL_HOLD, ("builder", "builder"), 3, BOTH),
    (DeadlockSubkind.ALL_CONNECT, ("connector", "connector"), 3, BOTH),
    (DeadlockSubkind.JAM, ("quitter", "quitter", "connector"), 1, BOTH),
    (DeadlockSubkind.WAITING_BAY, ("builder", "builder", "connector"), 2, BOTH),
    (DeadlockSubkind.IDLE_BAY, ("idle_connector", "idle_builder", "idle_builder", "connector"), 3, BOTH),
    (DeadlockSubkind.ONE_HOLDER, ("builder", "connector", "connector"), 3, BOTH),
    (DeadlockSubkind.LATE_ARRIVAL, ("dawdler", "connector"), 3, ("every_step",)),
    (DeadlockSubkind.NO_BEAM_COMING, ("connector", "connector", "homebody"), 3, BOTH),
    (DeadlockSubkind.NO_CONNECTOR, ("builder", "builder", "homebody"), 3, BOTH),
]
PARAMS = [pytest.param(s, r, c, f, id=f"{s.value}-{f}") for s, r, c, modes in CASES for f in modes]


def rule_sets(roles: tuple[str, ...]) -> dict:
    table = {**ROLES, **EXTRA_ROLES}
    return {i: make_rule_set(name, table[name]) for i, name in enumerate(roles)}


def test_every_subkind_belongs_to_one_kind_and_has_a_sentence():
    """The codes are defined once: each has its Fig. 7 kind and its description, and is built below."""
    assert set(SUBKIND_KIND) == set(SUBKIND_TEXT) == set(DeadlockSubkind)
    built = {s for s, *_ in CASES}
    assert set(DeadlockSubkind) - built == {DeadlockSubkind.UNEXPLAINED}
    assert all(len(s.value) <= 16 for s in DeadlockSubkind)  # deadlocks.subkind is VARCHAR(16)


@pytest.mark.parametrize(("subkind", "roles", "capacity", "firing"), PARAMS)
def test_each_subkind_built_on_purpose_is_classified_as_such(run_once, subkind, roles, capacity, firing):
    """The scripted team deadlocks with the intended sub-kind, under the kind it belongs to."""
    episode = run_once(deadlock_config(len(roles), firing, capacity), rule_sets(roles))
    deadlock = episode.deadlock
    assert episode.outcome is Outcome.DEADLOCK
    assert (deadlock.kind, deadlock.subkind) == (SUBKIND_KIND[subkind], subkind)


def test_jam_is_a_cycle_of_passage_waits(run_once):
    """Quitter 1 (going home from bay 1) and connector 2 (in bay 0, bound for vertex 2) wait for each other's bay."""
    episode = run_once(deadlock_config(3, "every_step", 1), rule_sets(("quitter", "quitter", "connector")))
    waits = {w.hosv: w for w in episode.deadlock.waits}
    assert (waits[1].task, waits[1].waiting_for, waits[1].target, waits[1].blocked_by) == (
        "return", "passage", "bay 0", (2,))
    assert (waits[2].task, waits[2].waiting_for, waits[2].target, waits[2].blocked_by) == (
        "connect vertex 2", "passage", "bay 1", (1,))


def test_one_holder_is_the_stranded_holder_of_fig_7b(run_once):
    """Builder 0 holds beam 0 for vertex 0; the connectors wait for beams 1 and 2 that nobody carries."""
    episode = run_once(deadlock_config(3), rule_sets(("builder", "connector", "connector")))
    waits = episode.deadlock.waits
    assert [(w.holding, w.waiting_for, w.target) for w in waits] == [
        (0, "connection", "vertex 0"), (None, "beams", "beams 1"), (None, "beams", "beams 2")]
    assert episode.deadlock.kind is DeadlockKind.OTHER  # the literal Fig. 7 kind is unchanged


def test_late_arrival_names_the_carrier_that_is_on_its_way(run_once):
    """The connector's wait expires while dawdler 0, who claims beam 0, stands in open space with it."""
    episode = run_once(deadlock_config(2), rule_sets(("dawdler", "connector")))
    dawdler, connector = episode.deadlock.waits
    assert (dawdler.holding, dawdler.place, dawdler.waiting_for) == (0, "space at cell 1", None)
    assert (connector.waiting_for, connector.target, connector.blocked_by) == ("beams", "beams 0, 1", (0,))
    assert episode.deadlock.detected_by == 1


def wait(hosv, **fields) -> HosvWait:
    base = dict(position=2, location=2, place="x", holding=None, task=None, waiting_for=None, target=None, since=0)
    return HosvWait(hosv=hosv, **{**base, **fields})


def test_a_holder_whose_connector_is_still_on_its_way_is_a_late_arrival():
    """Not buildable with the scripted roles in one triangle, so on a snapshot: the connector travels."""
    waits = (wait(0, holding=0, task="build beam 0", waiting_for="connection", target="vertex 0", blocked_by=(1,)),
             wait(1, task="connect vertex 0", location=3), wait(2, task="build beam 3", holding=3, location=3))
    assert subclassify(waits, DeadlockKind.OTHER, 0) is DeadlockSubkind.LATE_ARRIVAL


def test_a_snapshot_no_pattern_explains_is_unexplained():
    """The remainder has a code of its own, so a new pattern shows up in the tables instead of hiding."""
    assert subclassify((wait(0), wait(1)), DeadlockKind.OTHER, 0) is DeadlockSubkind.UNEXPLAINED


# --- stored and audited ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def stored(tmp_path_factory):
    """Every case, every-step firing, one iteration each, stored in one real SQLite file."""
    db = tmp_path_factory.mktemp("subkinds") / "subkinds.db"
    runs = {s: store_run(db, deadlock_config(len(r), "every_step", c), rule_sets(r)) for s, r, c, _ in CASES}
    return db, runs


def test_subkinds_are_stored_in_the_deadlocks_table(stored):
    db, runs = stored
    with sqlite3.connect(db) as connection:
        rows = dict(connection.execute("SELECT run_id, subkind FROM deadlocks WHERE iteration = 1"))
    assert {s: rows[run_id] for s, run_id in runs.items()} == {s: s.value for s in runs}


@pytest.mark.parametrize("subkind", [s for s, *_ in CASES], ids=[s.value for s, *_ in CASES])
def test_audit_shows_the_stored_subkind(stored, subkind):
    db, runs = stored
    verdict = audit_iteration(db, runs[subkind], 1).verdict
    assert (verdict.kind, verdict.subkind, verdict.subkind_recorded) == (SUBKIND_KIND[subkind].value, subkind.value,
                                                                         True)
    assert verdict.subkind_text == SUBKIND_TEXT[subkind]


def test_audit_text_and_json_carry_the_subkind(stored):
    db, runs = stored
    run = str(runs[DeadlockSubkind.ONE_HOLDER])
    env = {"COLUMNS": "200"}
    text = CliRunner().invoke(app, ["audit", "--db", str(db), "--run", run, "--iteration", "1"], env=env).output
    assert "sub-kind b_one_holder" in text and "stranded holder" in text
    data = json.loads(CliRunner().invoke(app, ["audit", "--db", str(db), "--run", run, "--iteration", "1",
                                               "--format", "json"], env=env).output)
    assert (data["verdict"]["kind"], data["verdict"]["subkind"]) == ("other", "b_one_holder")
    listing = json.loads(CliRunner().invoke(app, ["audit", "--db", str(db), "--run", run, "--format", "json"],
                                            env=env).output)
    assert [d["subkind"] for d in listing["deadlocks"]] == ["b_one_holder"]


def test_audit_derives_the_subkind_of_a_deadlock_stored_without_one(stored, tmp_path):
    """A deadlock stored before revision 0004 (subkind NULL) gets its sub-kind from the stored waits."""
    db, runs = stored
    copy = tmp_path / "old.db"
    copy.write_bytes(db.read_bytes())
    with sqlite3.connect(copy) as connection:
        connection.execute("UPDATE deadlock_snapshots SET subkind = 0")  # 0: NULL (deadlocks is a view over it)
        connection.execute("UPDATE deadlocks_wide SET subkind = NULL")
    for subkind, run_id in runs.items():
        verdict = audit_iteration(copy, run_id, 1).verdict
        assert (verdict.subkind, verdict.subkind_recorded) == (subkind.value, False)
