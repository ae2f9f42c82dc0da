"""The deadlocks of Fig. 7, each produced on purpose by a scripted team, with their wait-for graphs.

Geometry used throughout: one triangle (beams 0 = (0-1) and 1 = (0-2) in bay 0, beam 2 = (1-2) in
bay 1; vertex k in bay k), the JEM at cell 0, bays at cells 2, 3, 4 (jem_distance 2, spacing 1),
deadlock period 5. Every HOSV leaves the JEM at step 0, is in the open cell 1 at step 1 and enters
bay 0 (cell 2) at step 2, so a wait at a bay-0 location starts at step 2 and one for passage into
bay 0 at step 1 (the step it first asked for a slot).
"""

from __future__ import annotations

import pytest

from truss_des.sim.records import DeadlockKind, Outcome

FIRING = ["every_step", "decision_point"]


def config(hosv: int, firing: str, capacity: int = 3) -> dict:
    return {"hosv": hosv, "truss": {"triangles": 1}, "space": {"bay_capacity": capacity},
            "rules": {"firing": firing}, "iteration": {"deadlock_period": 5}}


def graph(deadlock) -> dict[int, tuple[int, ...]]:
    return {w.hosv: w.blocked_by for w in deadlock.waits}


@pytest.mark.parametrize("firing", FIRING)
def test_kind_a_every_hosv_holds_a_beam(run_once, team, firing):
    """Two builders hold beams 0 and 1 at bay 0 with nobody to connect vertex 0: kind (a) at step 2+5."""
    episode = run_once(config(2, firing), team("builder", "builder"))
    deadlock = episode.deadlock
    assert episode.outcome is Outcome.DEADLOCK and deadlock.kind is DeadlockKind.ALL_HOLD
    assert (deadlock.time, deadlock.detected_by) == (7, 0)
    assert [(w.holding, w.location, w.position) for w in deadlock.waits] == [(0, 1, 2), (1, 1, 2)]
    assert [(w.waiting_for, w.target, w.since) for w in deadlock.waits] == [("connection", "vertex 0", 2)] * 2
    assert graph(deadlock) == {0: (), 1: ()}  # nobody is coming to connect vertex 0
    assert episode.beams_placed == 2 and episode.vertices_connected == 0


@pytest.mark.parametrize("firing", FIRING)
def test_kind_a_with_a_holder_blocked_outside_a_full_bay(run_once, team, firing):
    """With bay capacity 1, builder 1 carrying beam 1 cannot enter bay 0 past builder 0: still (a), a 2-cycle."""
    episode = run_once(config(2, firing, capacity=1), team("builder", "builder"))
    deadlock = episode.deadlock
    assert deadlock.kind is DeadlockKind.ALL_HOLD
    # HOSV 1 has asked for bay 0 since step 1; its wait expires at 1+5 before HOSV 0's (2+5)
    assert (deadlock.time, deadlock.detected_by) == (6, 1)
    holder, blocked = deadlock.waits
    assert (holder.holding, holder.waiting_for, holder.target, holder.since) == (0, "connection", "vertex 0", 2)
    assert (blocked.holding, blocked.waiting_for, blocked.target, blocked.since) == (1, "passage", "bay 0", 1)
    assert (blocked.position, blocked.location) == (1, 3)  # in space, in front of bay 0
    # 0 waits for beam 1, which 1 brings; 1 waits for the slot in bay 0, which 0 occupies
    assert graph(deadlock) == {0: (1,), 1: (0,)}


@pytest.mark.parametrize("firing", FIRING)
def test_kind_b_every_hosv_waits_at_a_connecting_location(run_once, team, firing):
    """Two connectors wait at vertices 0 and 1 for beams nobody brings: kind (b)."""
    episode = run_once(config(2, firing), team("connector", "connector"))
    deadlock = episode.deadlock
    assert episode.outcome is Outcome.DEADLOCK and deadlock.kind is DeadlockKind.ALL_CONNECT
    assert (deadlock.time, deadlock.detected_by) == (7, 0)
    assert [(w.task, w.location, w.position, w.holding) for w in deadlock.waits] == [
        ("connect vertex 0", 2, 2, None), ("connect vertex 1", 2, 3, None)]
    # vertex 0 needs beams 0 and 1, vertex 1 needs beams 0 and 2; vertex 1 is one cell further
    assert [(w.waiting_for, w.target, w.since) for w in deadlock.waits] == [
        ("beams", "beams 0, 1", 2), ("beams", "beams 0, 2", 3)]
    assert graph(deadlock) == {0: (), 1: ()}  # no HOSV claims any of those beams
    assert episode.beams_placed == 0


@pytest.mark.parametrize("firing", FIRING)
def test_kind_b_includes_a_connector_still_heading_to_its_vertex(run_once, team, firing):
    """A connector blocked on its way to vertex 1 by the connector filling bay 0 still makes it (b)."""
    episode = run_once(config(2, firing, capacity=1), team("connector", "connector"))
    deadlock = episode.deadlock
    assert deadlock.kind is DeadlockKind.ALL_CONNECT
    assert (deadlock.time, deadlock.detected_by) == (6, 1)
    waiting, heading = deadlock.waits
    assert (waiting.waiting_for, waiting.target, waiting.since) == ("beams", "beams 0, 1", 2)
    assert (heading.task, heading.waiting_for, heading.target, heading.since) == (
        "connect vertex 1", "passage", "bay 0", 1)
    assert graph(deadlock) == {0: (), 1: (0,)}


@pytest.mark.parametrize("firing", FIRING)
def test_kind_c_connector_cannot_reach_its_vertex_past_waiting_holders(run_once, team, firing):
    """Bay 0 holds 2: builders 0 and 1 fill it holding beams, connector 2 cannot get in to connect: (c)."""
    episode = run_once(config(3, firing, capacity=2), team("builder", "builder", "connector"))
    deadlock = episode.deadlock
    assert episode.outcome is Outcome.DEADLOCK and deadlock.kind is DeadlockKind.BLOCKED
    assert (deadlock.time, deadlock.detected_by) == (6, 2)
    h0, h1, connector = deadlock.waits
    assert [(w.holding, w.waiting_for, w.target, w.since) for w in (h0, h1)] == [
        (0, "connection", "vertex 0", 2), (1, "connection", "vertex 0", 2)]
    assert (connector.holding, connector.task, connector.position) == (None, "connect vertex 0", 1)
    assert (connector.waiting_for, connector.target, connector.since) == ("passage", "bay 0", 1)
    # the holders wait for the connector, the connector waits for the slots the holders occupy
    assert graph(deadlock) == {0: (2,), 1: (2,), 2: (0, 1)}
    assert "bay 0" in deadlock.reason and "HOSV 2" in deadlock.reason


@pytest.mark.parametrize("firing", FIRING)
def test_kind_c_passer_cannot_get_through_a_bay_full_of_idle_hosvs(run_once, team, firing):
    """Three HOSVs finish vertex 0 and stay in bay 0 (capacity 3); connector 3 bound for vertex 1 is stuck: (c)."""
    episode = run_once(config(4, firing), team("idle_connector", "idle_builder", "idle_builder", "connector"))
    deadlock = episode.deadlock
    assert deadlock.kind is DeadlockKind.BLOCKED
    assert (deadlock.time, deadlock.detected_by) == (6, 3)
    assert episode.vertices_connected == 1  # vertex 0 was connected at step 2
    idle, passer = deadlock.waits[:3], deadlock.waits[3]
    assert all(w.waiting_for is None and w.holding is None and w.position == 2 for w in idle)
    assert (passer.task, passer.waiting_for, passer.target, passer.since) == (
        "connect vertex 1", "passage", "bay 0", 1)
    assert graph(deadlock) == {0: (), 1: (), 2: (), 3: (0, 1, 2)}


def test_no_deadlock_record_when_the_iteration_completes(run_once, team):
    """A completed iteration carries no deadlock record."""
    episode = run_once({"hosv": 3, "truss": {"triangles": 1}}, team("builder", "builder", "connector"))
    assert episode.outcome is Outcome.COMPLETE and episode.deadlock is None


@pytest.mark.parametrize(("period", "time"), [(1, 3), (5, 7), (12, 14)])
def test_deadlock_is_detected_exactly_one_period_after_the_wait_began(run_once, team, period, time):
    """The holders' wait starts at step 2 and is declared a deadlock at step 2 + deadlock_period."""
    data = config(2, "every_step")
    data["iteration"]["deadlock_period"] = period
    episode = run_once(data, team("builder", "builder"))
    assert episode.deadlock.time == episode.steps == time


def test_kind_other_when_holders_wait_for_a_connector_that_is_not_coming_back(run_once, team):
    """Holders waiting at bay 0 while the third HOSV idles at the JEM are neither (a), (b) nor (c)."""
    episode = run_once(config(3, "every_step"), team("builder", "builder", "homebody"))
    assert episode.deadlock.kind is DeadlockKind.OTHER
    assert graph(episode.deadlock) == {0: (), 1: (), 2: ()}
    assert episode.deadlock.waits[2].waiting_for is None and episode.deadlock.waits[2].place == "JEM"
