"""The chain geometry (``truss.geometry = "chain"``): its structure, and a scripted team's hand-computed build.

Chain of T "triangles": 2T+1 beams end to end, 2T joints, joint j joining beams j and j+1. Bay k
holds joint k and beam k+1; bay 0 also beam 0. With jem_distance 2 and spacing 1, bay k is at cell
2 + k. Team as in ``tests/test_sim_scripted.py``: HOSVs 0 and 1 builders, HOSV 2 the connector.

T = 1: beams 0, 1 in bay 0 (cell 2), beam 2 in bay 1 (cell 3); joint 0 needs beams 0, 1, joint 1
needs beams 1, 2. Both firing modes:
  t0  H0 takes beam 0, H1 beam 1, H2 heads for joint 0; t2 all arrive in bay 0, H2 connects joint 0
      (beams 0, 1 fixed); H0 and H1 go back, H2 heads for joint 1 (cell 3)
  t3  H2 waits at joint 1 for beam 2; t4 H0 and H1 reach the JEM: H0 takes beam 2 (the last), H1 stays
  t7  H0 places beam 2 in bay 1 (three cells out): joint 1 connects, the truss is complete -> 7 steps
  (the Warren triangle needs 8: its last vertex is one bay further on)

T = 2: beams 0, 1 in bay 0; beam k+1 in bay k (cells 3, 4, 5 for beams 2, 3, 4); joint k in bay k.
  t2  joint 0 connected; H0, H1 go back; H2 heads for joint 1 (arrives t3)
  t4  H0 takes beam 2 (bay 1), H1 beam 3 (bay 2)
  t7  H0 places beam 2: joint 1 connects (beams 1, 2); H0 goes back, H2 heads for joint 2 (cell 4)
  t8  H1 places beam 3, then H2 arrives at joint 2 and connects it (beams 2, 3); H1 goes back, H2
      heads for joint 3 (cell 5, arrives t9)
  t10 H0 is back at the JEM (three cells from bay 1) and takes beam 4, the last; H1 arrives at t12
      and stays
  t15 H0 places beam 4 in bay 3 (five cells out): joint 3 connects -> 15 steps
"""

from __future__ import annotations

import pytest

from truss_des.config import ConfigError, build_config
from truss_des.sim.records import DeadlockKind, DeadlockSubkind, Outcome
from truss_des.sim.truss import Truss

HAND_COMPUTED_STEPS = [
    # triangles, firing, steps
    (1, "every_step", 7),
    (1, "decision_point", 7),
    (2, "every_step", 15),
    (2, "decision_point", 15),
]


def chain(triangles: int, firing: str = "every_step", hosv: int = 3) -> dict:
    return {"hosv": hosv, "truss": {"triangles": triangles, "geometry": "chain"}, "rules": {"firing": firing}}


def actions(episode, hosv: int) -> list[tuple[int, int]]:
    return [(t, action) for (t, _state, _rule, action, _ok, _pos) in episode.hosvs[hosv].fired if t < episode.steps]


def test_the_papers_chain_has_13_beams_12_joints_two_beams_at_each():
    truss = Truss(6, "chain")
    assert (len(truss.beams), truss.vertex_count, truss.bay_count) == (13, 12, 12)
    assert all(truss.incident[j] == (j, j + 1) for j in range(12))
    assert [(b.left, b.right) for b in truss.beams[:3]] == [(0, 0), (0, 1), (1, 2)]
    assert (truss.beams[12].left, truss.beams[12].right) == (11, 11)
    assert [b.label for b in (truss.beams[0], truss.beams[5], truss.beams[12])] == [
        "beam 0 (end at 0)", "beam 5 (4-5)", "beam 12 (end at 11)"]


def test_chain_bays_hold_a_joint_and_the_beam_that_starts_there():
    """Bay 0: beams 0, 1 and joint 0 (a crew of three); bay k: joint k and beam k+1 (a crew of two)."""
    truss = Truss(6, "chain")
    assert [truss.bay_of_beam(b) for b in range(13)] == [0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]
    assert [truss.bay_of_vertex(j) for j in range(12)] == list(range(12))


def test_warren_is_the_default_and_unchanged():
    config = build_config({})
    assert config.truss.geometry == "warren"
    truss = Truss(6)
    assert (len(truss.beams), truss.vertex_count) == (13, 8)
    assert truss.incident[1] == (0, 2, 3)


def test_chain_corridor_is_longer_so_the_derived_deadlock_period_is_too():
    """12 bays: the last at cell 2 + 11 = 13, so two round trips are 52 steps (Warren: 36)."""
    assert build_config({"truss": {"geometry": "chain"}}).deadlock_period == 52
    assert build_config({}).deadlock_period == 36


def test_geometry_is_validated():
    with pytest.raises(ConfigError, match="truss.geometry"):
        build_config({"truss": {"geometry": "pratt"}})
    with pytest.raises(ValueError, match="unknown truss geometry"):
        Truss(1, "pratt")


def test_geometry_at_its_default_leaves_the_fingerprint_of_older_configurations_alone():
    assert build_config({"truss": {"geometry": "warren"}}).fingerprint() == build_config({}).fingerprint()
    assert build_config({"truss": {"geometry": "chain"}}).fingerprint() != build_config({}).fingerprint()


@pytest.mark.parametrize(("triangles", "firing", "steps"), HAND_COMPUTED_STEPS)
def test_three_hosvs_build_the_chain_in_the_hand_computed_steps(run_once, team, triangles, firing, steps):
    episode = run_once(chain(triangles, firing), team("builder", "builder", "connector"))
    assert episode.outcome is Outcome.COMPLETE and episode.steps == steps
    assert (episode.beams_placed, episode.vertices_connected) == (2 * triangles + 1, 2 * triangles)


def test_every_step_timeline_of_the_one_triangle_chain(run_once, team):
    """1 bring / continue, 0 stay, 3 go back, 2 go to (or continue to) a connecting location."""
    episode = run_once(chain(1), team("builder", "builder", "connector"))
    assert actions(episode, 0) == [(0, 1), (1, 1), (2, 3), (3, 3), (4, 1), (5, 1), (6, 1)]
    assert actions(episode, 1) == [(0, 1), (1, 1), (2, 3), (3, 3), (4, 0), (5, 0), (6, 0)]
    assert actions(episode, 2) == [(0, 2), (1, 2), (2, 2), (3, 0), (4, 0), (5, 0), (6, 0)]


def test_decision_point_timeline_of_the_one_triangle_chain(run_once, team):
    episode = run_once(chain(1, "decision_point"), team("builder", "builder", "connector"))
    assert actions(episode, 0) == [(0, 1), (2, 3), (4, 1)]
    assert actions(episode, 2) == [(0, 2), (2, 2), (3, 0)]


def test_a_chain_holder_waits_for_the_joint_on_its_left(run_once, team):
    """Builders alone: beam 0 and beam 1 wait for joint 0, nobody connects it: kind (a)."""
    data = chain(1, hosv=2)
    data["iteration"] = {"deadlock_period": 5}
    deadlock = run_once(data, team("builder", "builder")).deadlock
    assert (deadlock.kind, deadlock.subkind) == (DeadlockKind.ALL_HOLD, DeadlockSubkind.ALL_HOLD)
    assert [(w.place, w.target) for w in deadlock.waits] == [("beam 0 (end at 0)", "vertex 0"),
                                                             ("beam 1 (0-1)", "vertex 0")]


def test_narrow_bays_still_block_in_the_chain(run_once, team):
    """Fig. 7c: three HOSVs that finished joint 0 stay in bay 0 (capacity 3); the connector for joint 1 is stuck."""
    data = chain(1, hosv=4)
    data["iteration"] = {"deadlock_period": 5}
    episode = run_once(data, team("idle_connector", "idle_builder", "idle_builder", "connector"))
    assert episode.vertices_connected == 1
    assert (episode.deadlock.kind, episode.deadlock.subkind) == (DeadlockKind.BLOCKED, DeadlockSubkind.IDLE_BAY)
    assert episode.deadlock.waits[3].target == "bay 0"


def test_a_chain_learning_run_is_reproducible():
    """The learner builds the configured geometry (LearningRun), and a run stays a function of its config."""
    from truss_des.sim.learner import learn

    config = build_config({"hosv": 5, "seed": 2, "truss": {"geometry": "chain"},
                           "convergence": {"max_iterations": 30}})
    first, second = learn(config), learn(config)
    assert [(r.outcome, r.steps) for r in first[0]] == [(r.outcome, r.steps) for r in second[0]]
    # complete exactly when all 12 joints are connected (a Warren truss would stop at 8 vertices)
    assert all((r.vertices_connected == 12) == (r.outcome is Outcome.COMPLETE) for r in first[0])
    assert max(r.vertices_connected for r in first[0]) > 8  # this seed gets past a Warren truss's 8 vertices
