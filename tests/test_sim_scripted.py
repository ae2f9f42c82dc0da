"""A scripted cooperative team builds the truss in exactly the number of steps worked out by hand.

Team: HOSVs 0 and 1 are builders (bring a beam, hold it until it is connected, go back for
another, stay at the JEM once none are left), HOSV 2 is a connector (go to the leftmost free
vertex, wait for its beams, go on to the next). Geometry: jem_distance 2, bay_spacing 1, bay k at
cell 2 + k, bay capacity 3. Beam (a-b) lies in bay a; vertex k in bay k. Travelling one cell takes
one step; an HOSV that arrives at step t places its beam (or starts waiting) at t. Simultaneous
events run in HOSV order 0, 1, 2 (SimPy orders them by scheduling), so when both builders return to
the JEM together HOSV 0 takes the next beam.

One triangle: beams 0 (0-1), 1 (0-2) in bay 0, beam 2 (1-2) in bay 1; vertex 0 needs beams 0, 1;
vertex 1 needs 0, 2; vertex 2 needs 1, 2.

every_step (a rule fires every step):
  t0  H0 takes beam 0, H1 beam 1, H2 heads for vertex 0; all move to cell 1
  t1  all continue into bay 0 (cell 2)
  t2  H0, H1 arrive and place beams 0, 1 and fire "stay"; H2 arrives, connects vertex 0 (fixing
      beams 0, 1, so H0 and H1 may let go) and fires "go to the next vertex": vertex 1, cell 3
  t3  H2 arrives at vertex 1 and waits for beam 2; H0, H1 fire "go back" (cell 1)
  t4  H0, H1 reach cell 0 ...  t5 they are at the JEM: H0 takes beam 2 (the last), H1 stays
  t6, t7  H0 moves through bay 0 into bay 1; t8 H0 places beam 2: vertex 1 connects (beams 0, 2);
      H2 fires "next vertex": vertex 2, cell 4
  t9  H2 arrives at vertex 2, whose beams 1 and 2 are in place: connected, truss complete -> 9 steps

decision_point (rules fire at the JEM, on arrival and when a wait ends; a trip is one firing):
  as above until t2, except that H0 and H1 are woken by the connection of vertex 0 at t2 itself
  and fire "go back" at t2, not t3; at the JEM at t4, H0 takes beam 2, places it at t7 (vertex 1
  connects), H2 heads for vertex 2 at t7 and connects it at t8 -> 8 steps

Two triangles: beams 0 (0-1), 1 (0-2) in bay 0; 2 (1-2), 3 (1-3) in bay 1; 4 (2-3) in bay 2.
Vertex 0 needs 0, 1; vertex 1 needs 0, 2, 3; vertex 2 needs 1, 2, 4; vertex 3 needs 3, 4.

every_step:
  t0-t2  as above (vertex 0 connected at t2; H2 to vertex 1, arriving t3)
  t5  H0, H1 back at the JEM: H0 takes beam 2, H1 beam 3 (one beam left)
  t8  both arrive at bay 1: H0 places beam 2 and fires "stay"; H1 places beam 3, vertex 1 connects,
      both builders are freed; H1 fires "go back" at t8, H2 "next vertex" (2, cell 4, arrives t9)
  t9  H0 fires "go back" (it fired its stay at t8 before the connection)
  t11 H1 at the JEM takes beam 4 (bay 2, cell 4); t12 H0 at the JEM: no beams, stays
  t15 H1 places beam 4: vertex 2 connects (1, 2, 4); H2 heads for vertex 3 (cell 5)
  t16 H2 arrives at vertex 3 (beams 3, 4 in place): complete -> 16 steps

decision_point:
  t2  vertex 0 connected; H0, H1 fire "go back" at once, H2 heads for vertex 1 (arrives t3)
  t4  H0 takes beam 2, H1 beam 3; t7 both arrive: H0 places 2 and waits, H1 places 3: vertex 1
      connects; H1 fires "go back" at once, H0 when its wait ends at t7, H2 to vertex 2 (arrives t8)
  t10 H1 (scheduled first) takes beam 4; H0 finds none; t14 H1 places beam 4, vertex 2 connects,
      H2 heads for vertex 3; t15 vertex 3 connected: complete -> 15 steps
"""

from __future__ import annotations

import pytest

from truss_des.sim.records import Outcome

HAND_COMPUTED_STEPS = [
    # triangles, firing, steps
    (1, "every_step", 9),
    (1, "decision_point", 8),
    (2, "every_step", 16),
    (2, "decision_point", 15),
]


def coop(triangles: int, firing: str) -> dict:
    return {"hosv": 3, "truss": {"triangles": triangles}, "rules": {"firing": firing}}


def actions(episode, hosv: int) -> list[tuple[int, int]]:
    """(time, action) of the rules one HOSV fired before the iteration ended."""
    return [(t, action) for (t, _state, _rule, action, _ok, _pos) in episode.hosvs[hosv].fired if t < episode.steps]


@pytest.mark.parametrize(("triangles", "firing", "steps"), HAND_COMPUTED_STEPS)
def test_scripted_team_completes_in_the_hand_computed_steps(run_once, team, triangles, firing, steps):
    """Two builders and a connector complete the truss in exactly the steps of the hand timeline."""
    episode = run_once(coop(triangles, firing), team("builder", "builder", "connector"))
    assert episode.outcome is Outcome.COMPLETE
    assert episode.steps == steps
    assert episode.beams_placed == 2 * triangles + 1 and episode.vertices_connected == triangles + 2
    assert episode.deadlock is None


def test_every_step_timeline_of_one_triangle_matches_the_hand_timeline(run_once, team):
    """Every rule each HOSV fires in the one-triangle every_step run, step by step, is the hand timeline's."""
    episode = run_once(coop(1, "every_step"), team("builder", "builder", "connector"))
    # 1 bring a beam / continue, 0 stay, 3 go back, 2 go to (or continue to) a connecting location
    assert actions(episode, 0) == [(0, 1), (1, 1), (2, 0), (3, 3), (4, 3), (5, 1), (6, 1), (7, 1), (8, 3)]
    assert actions(episode, 1) == [(0, 1), (1, 1), (2, 0), (3, 3), (4, 3), (5, 0), (6, 0), (7, 0), (8, 0)]
    assert actions(episode, 2) == [(0, 2), (1, 2), (2, 2), (3, 0), (4, 0), (5, 0), (6, 0), (7, 0), (8, 2)]


def test_decision_point_timeline_of_one_triangle_matches_the_hand_timeline(run_once, team):
    """In decision_point mode a trip is one firing, and a freed holder fires the moment it is freed."""
    episode = run_once(coop(1, "decision_point"), team("builder", "builder", "connector"))
    assert actions(episode, 0) == [(0, 1), (2, 0), (2, 3), (4, 1), (7, 3)]
    assert actions(episode, 1) == [(0, 1), (2, 0), (2, 3), (4, 0), (5, 0), (6, 0), (7, 0)]
    assert actions(episode, 2) == [(0, 2), (2, 2), (3, 0), (7, 2)]


def test_fired_rules_record_the_local_state_they_matched(run_once, team):
    """The detector's state in the trace is what the HOSV saw: e.g. builder 0 in the one-triangle run."""
    from truss_des.config import build_config
    from truss_des.sim.learner import reinforce

    data = coop(1, "every_step")
    episode = run_once(data, team("builder", "builder", "connector"))
    trace = [f for f in reinforce(build_config(data), episode) if f.hosv == 0]
    states = [f.state.as_tuple() for f in trace[:6]]
    # (previous action, location, beams remain, connected):
    # JEM with beams; in space after "bring"; at beam 0 not yet connected; at beam 0 connected;
    # in space after "go back"; at the JEM after "go back" with beam 2 still there
    assert states == [(0, 0, 1, 0), (1, 3, 1, 0), (1, 1, 1, 0), (0, 1, 1, 1), (3, 3, 1, 0), (3, 0, 1, 0)]
    assert [f.position for f in trace[:6]] == [0, 1, 2, 2, 1, 0]


@pytest.mark.parametrize(("triangles", "firing", "steps"), HAND_COMPUTED_STEPS)
def test_no_rule_fires_after_the_iteration_has_ended(run_once, team, triangles, firing, steps):
    """Every fired rule happens before the iteration's end time (an iteration of s steps has steps 0..s-1).

    Fails today: the last connection happens at step s inside HOSV 2's process, but builders whose
    step-s events were scheduled earlier have already been resumed at s and fired a rule for the
    step after the end (every_step: HOSVs 0 and 1 at 9; decision_point: HOSV 1 at 8). Those rules
    are reinforced like the others, and which HOSVs get one depends only on the event order.
    """
    episode = run_once(coop(triangles, firing), team("builder", "builder", "connector"))
    late = [(h.id, t) for h in episode.hosvs for (t, *_rest) in h.fired if t >= episode.steps]
    assert late == []


def test_no_rule_fires_at_the_step_a_deadlock_is_declared(run_once, team):
    """A deadlock declared at step s ends the iteration for all HOSVs: no one fires a rule at s.

    Fails today: in the (c) set-up HOSV 2 declares the deadlock at step 6, but HOSVs 0 and 1 were
    resumed first and fired their step-6 stays, so they have 7 fired rules and HOSV 2 has 6.
    """
    data = {"hosv": 3, "truss": {"triangles": 1}, "space": {"bay_capacity": 2}, "iteration": {"deadlock_period": 5}}
    episode = run_once(data, team("builder", "builder", "connector"))
    assert episode.deadlock.time == 6
    assert [len(h.fired) for h in episode.hosvs] == [6, 6, 6]


def test_an_hosv_carrying_a_beam_cannot_go_to_connect(run_once, rule_set):
    """An HOSV that carries a beam and fires 'go to a connecting location' does not do it (section 3.2, i)."""
    confused = rule_set("confused", [("# 0 1 #", 1), ("1 3 # #", 2), ("2 3 # #", 2)])
    episode = run_once({"hosv": 1, "truss": {"triangles": 1}, "iteration": {"max_steps": 6}}, {0: confused})
    fired = episode.hosvs[0].fired
    # step 0: takes beam 0 and moves to cell 1; from step 1 on it keeps asking to connect, in vain
    assert [(action, performed, position) for (_t, _s, _r, action, performed, position) in fired] == [
        (1, True, 0)] + [(2, False, 1)] * 5
    assert episode.outcome is Outcome.STEP_CAP
    assert episode.hosvs[0].carrying and episode.beams_placed == 0 and episode.vertices_connected == 0
