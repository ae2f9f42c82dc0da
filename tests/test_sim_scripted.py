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

Every step has two phases (see events.DecisionPhase): first every HOSV finishes the move it started
in the previous step (arrivals, the connecting routine, the iteration's end), then every HOSV
decides. So an HOSV always decides on the world after all of this instant's arrivals.

every_step (a rule fires every step):
  t0  H0 takes beam 0, H1 beam 1, H2 heads for vertex 0; all move to cell 1
  t1  all continue into bay 0 (cell 2)
  t2  arrivals: H0, H1 place beams 0, 1; H2 reaches vertex 0 and connects it (beams 0, 1 fixed).
      decisions: H0, H1 see "connected" and fire "go back"; H2 fires "next vertex" (vertex 1, cell 3)
  t3  H2 arrives at vertex 1 and waits (needs beam 2): "stay"; H0, H1 continue home
  t4  H0, H1 reach the JEM: H0 takes beam 2 (the last), H1 finds none and stays
  t5, t6  H0 moves through cell 1 and bay 0; t7 H0 places beam 2 in bay 1: vertex 1 connects;
      decisions: H0 "go back", H2 "next vertex" (vertex 2, cell 4)
  t8  H2 arrives at vertex 2, whose beams 1 and 2 are in place: connected, truss complete -> 8 steps

decision_point (rules fire at the JEM, on arrival and when a wait ends; a trip is one firing):
  the same timeline with fewer firings: H0 fires at t0 (bring), t2 (go back), t4 (bring), t7 (go
  back); H2 at t0, t2 (next vertex), t3 (wait), t7 (next vertex) -> 8 steps

Two triangles: beams 0 (0-1), 1 (0-2) in bay 0; 2 (1-2), 3 (1-3) in bay 1; 4 (2-3) in bay 2.
Vertex 0 needs 0, 1; vertex 1 needs 0, 2, 3; vertex 2 needs 1, 2, 4; vertex 3 needs 3, 4.
Both modes:
  t2  vertex 0 connected; H0, H1 go back, H2 heads for vertex 1 (arrives t3)
  t4  H0 takes beam 2, H1 beam 3; t7 both place them: vertex 1 connects; both go back, H2 heads
      for vertex 2 (arrives t8)
  t10 H0 and H1 back at the JEM (three cells from bay 1): H0 takes beam 4 (the last), H1 stays;
      t14 H0 places beam 4 in bay 2 (four cells out): vertex 2 connects, H2 heads for vertex 3
  t15 H2 arrives at vertex 3 (beams 3, 4 in place): complete -> 15 steps
"""

from __future__ import annotations

import pytest

from truss_des.sim.records import Outcome, expand_states, fired_rules

HAND_COMPUTED_STEPS = [
    # triangles, firing, steps
    (1, "every_step", 8),
    (1, "decision_point", 8),
    (2, "every_step", 15),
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
    assert actions(episode, 0) == [(0, 1), (1, 1), (2, 3), (3, 3), (4, 1), (5, 1), (6, 1), (7, 3)]
    assert actions(episode, 1) == [(0, 1), (1, 1), (2, 3), (3, 3), (4, 0), (5, 0), (6, 0), (7, 0)]
    assert actions(episode, 2) == [(0, 2), (1, 2), (2, 2), (3, 0), (4, 0), (5, 0), (6, 0), (7, 2)]


def test_decision_point_timeline_of_one_triangle_matches_the_hand_timeline(run_once, team):
    """In decision_point mode a trip is one firing, and a freed holder fires the moment it is freed."""
    episode = run_once(coop(1, "decision_point"), team("builder", "builder", "connector"))
    assert actions(episode, 0) == [(0, 1), (2, 3), (4, 1), (7, 3)]
    assert actions(episode, 1) == [(0, 1), (2, 3), (4, 0), (5, 0), (6, 0), (7, 0)]
    assert actions(episode, 2) == [(0, 2), (2, 2), (3, 0), (7, 2)]


def test_fired_rules_record_the_local_state_they_matched(run_once, team):
    """The detector's state in the trace is what the HOSV saw: e.g. builder 0 in the one-triangle run."""
    from truss_des.config import build_config
    from truss_des.sim.learner import reinforce

    data = coop(1, "every_step")
    episode = run_once(data, team("builder", "builder", "connector"))
    trace = [f for f in fired_rules(expand_states(reinforce(build_config(data), episode))) if f.hosv == 0]
    states = [f.state.as_tuple() for f in trace[:6]]
    # (previous action, location, beams remain, connected):
    # JEM with beams; in space after "bring"; at beam 0, already connected by this instant's arrival
    # of the connector; in space after "go back"; at the JEM with beam 2 still there; carrying the
    # last beam, none left at the JEM
    assert states == [(0, 0, 1, 0), (1, 3, 1, 0), (1, 1, 1, 1), (3, 3, 1, 0), (3, 0, 1, 0), (1, 3, 0, 0)]
    assert [f.position for f in trace[:6]] == [0, 1, 2, 1, 0, 1]


@pytest.mark.parametrize(("triangles", "firing", "steps"), HAND_COMPUTED_STEPS)
def test_no_rule_fires_after_the_iteration_has_ended(run_once, team, triangles, firing, steps):
    """Every fired rule happens before the iteration's end time (an iteration of s steps has steps 0..s-1).

    Guards the two-phase step: the last connection happens at step s in one HOSV's process, and
    HOSVs resumed earlier at s must not fire a rule for the step after the end.
    """
    episode = run_once(coop(triangles, firing), team("builder", "builder", "connector"))
    late = [(h.id, t) for h in episode.hosvs for (t, *_rest) in h.fired if t >= episode.steps]
    assert late == []


def test_no_rule_fires_at_the_step_a_deadlock_is_declared(run_once, team):
    """A deadlock declared at step s ends the iteration for all HOSVs: no one fires a rule at s.

    In the (c) set-up HOSV 2 declares the deadlock at step 6; HOSVs 0 and 1, resumed first at 6,
    must not fire their step-6 stays.
    """
    data = {"hosv": 3, "truss": {"triangles": 1}, "space": {"bay_capacity": 2}, "iteration": {"deadlock_period": 5}}
    episode = run_once(data, team("builder", "builder", "connector"))
    assert episode.deadlock.time == 6
    assert [len(h.fired) for h in episode.hosvs] == [6, 6, 6]


def test_an_hosv_carrying_a_beam_cannot_go_to_connect(run_once, rule_set):
    """An HOSV that carries a beam and fires 'go to a connecting location' does not do it (section 3.2, i)."""
    # after a refused action the previous *performed* action is "stay" (0), hence the "0 3" rule
    confused = rule_set("confused", [("# 0 1 #", 1), ("1 3 # #", 2), ("0 3 # #", 2)])
    episode = run_once({"hosv": 1, "truss": {"triangles": 1}, "iteration": {"max_steps": 6}}, {0: confused})
    fired = episode.hosvs[0].fired
    # step 0: takes beam 0 and moves to cell 1; from step 1 on it keeps asking to connect, in vain
    assert [(action, performed, position) for (_t, _s, _r, action, performed, position) in fired] == [
        (1, True, 0)] + [(2, False, 1)] * 5
    assert episode.outcome is Outcome.STEP_CAP
    assert episode.hosvs[0].carrying and episode.beams_placed == 0 and episode.vertices_connected == 0
