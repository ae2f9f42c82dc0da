"""The optimum (``truss-des optimum``): its world is the simulator's, its answer a brute force's, its schedule replays.

* The step function of :mod:`truss_des.optimum.model` restates the SimPy world; random schedules (small
  bays, so that HOSVs are refused slots and let in mid-step, which reorders the decisions) replayed in
  both forms of the simulator and in the model give the same position of every HOSV at every step,
  the same outcome and the same steps.
* The search's optimum on small trusses equals a brute force written independently and simply:
  breadth-first over *every* joint action (all 4^N, no reduction of the actions, no heuristic, no
  dominance), states merged only when identical.
* The flow relaxation's constraints (:mod:`truss_des.optimum.relax`) are facts of the real world: pinned
  to the counts and connections of real complete schedules on random worlds it stays feasible; its
  lower bound never exceeds the brute force's optimum; and the schedules the heuristic searches of
  :mod:`truss_des.optimum.upper` find replay in the simulator in exactly their steps.
* The optimal schedule, fired by a scripted team (:class:`~truss_des.optimum.replay.ScheduledAgent`)
  in the SimPy world, completes in exactly the optimum's steps.
"""

from __future__ import annotations

import itertools
import json
import random
import re
import time

import pytest
from typer.testing import CliRunner

from truss_des.cli.main import app
from truss_des.config import build_config
from truss_des.optimum import model, relax, search, upper
from truss_des.optimum.optimum import compute, verify, world_config
from truss_des.optimum.replay import replay
from truss_des.sim.records import Outcome

runner = CliRunner()

# small worlds: one triangle, the JEM next to the truss, a short deadlock period (few distinct waits)
SMALL = {"space": {"jem_distance": 1}, "iteration": {"deadlock_period": 5}}


def small(hosv: int = 3, geometry: str = "warren", triangles: int = 1, **changes):
    data = {"hosv": hosv, "truss": {"triangles": triangles, "geometry": geometry}, **SMALL, **changes}
    return build_config(data)


def brute_force(g: model.Geometry, limit: int) -> int | None:
    """The fewest steps to completion over every joint action, breadth first; None if no state is left."""
    start = model.initial(g)
    layer, seen = [start], {start.key()}
    for _ in range(limit):
        following = []
        for state in layer:
            for joint in itertools.product(range(4), repeat=g.hosv):
                nxt = model.step(g, state, joint)
                if nxt.outcome == "complete":
                    return nxt.t
                if nxt.outcome is None and nxt.key() not in seen:
                    seen.add(nxt.key())
                    following.append(nxt)
        layer = following
        if not layer:
            return None
    raise AssertionError(f"no answer within {limit} steps")


# --- the model is the simulator -------------------------------------------------------------------------

def model_trajectory(g: model.Geometry, schedule):
    """(outcome, steps, position of every HOSV by index before each step) of ``schedule`` in the model."""
    state = model.initial(g)
    positions = []
    while True:
        joint = [row[state.t] if state.t < len(row) else 0 for row in schedule]
        nxt = model.step(g, state, joint)
        if nxt.outcome == "deadlock":
            return "deadlock", nxt.t, positions
        positions.append([h[model.POS] for h in state.by_label()])
        state = nxt
        if state.outcome is not None:
            return state.outcome, state.t, positions


def simulator_trajectory(config, schedule, form):
    episode = replay(config, schedule, form=form)
    fired = [hosv.fired for hosv in episode.hosvs]
    positions = [[fired[i][t][5] for i in range(config.hosv)] for t in range(episode.steps)]
    return episode.outcome.value, episode.steps, positions


@pytest.mark.parametrize("seed", range(4))
def test_random_schedules_do_the_same_in_the_model_and_in_the_simulator(form, seed):
    """Positions at every step, outcome and steps agree, on random worlds whose bays refuse and reorder HOSVs."""
    rng = random.Random(seed)
    reordered = 0
    for _ in range(25):
        config = build_config({
            "hosv": rng.randint(2, 6),
            "truss": {"triangles": rng.randint(1, 3), "geometry": rng.choice(["warren", "chain"])},
            "space": {"bay_capacity": rng.randint(1, 3), "jem_distance": rng.randint(1, 3),
                      "bay_spacing": rng.randint(1, 2)},
            "iteration": {"deadlock_period": rng.randint(3, 12), "max_steps": 60},
        })
        g = model.Geometry.of(config)
        weights = [rng.random() for _ in range(4)]
        schedule = [[rng.choices(range(4), weights)[0] for _ in range(60)] for _ in range(config.hosv)]
        assert model_trajectory(g, schedule) == simulator_trajectory(config, schedule, form)
        state = model.initial(g)
        while state.outcome is None:
            order = [h[model.LABEL] for h in state.hosvs]
            state = model.step(g, state, [row[state.t] for row in schedule])
            reordered += order != [h[model.LABEL] for h in state.hosvs]
    assert reordered > 0  # the decision order did change: the order rule was exercised


def test_the_model_reads_the_geometry_and_space_of_the_simulation():
    """Cells, incidences and the derived deadlock period come from Truss and Config, not from copies."""
    g = model.Geometry.of(build_config({}))
    assert (g.beams, g.vertices, g.capacity, g.period) == (13, 8, 3, 36)
    assert g.beam_cell[:4] == (2, 2, 3, 3) and g.vertex_cell == tuple(range(2, 10))
    assert g.incident[1] == (0, 2, 3)
    chain = model.Geometry.of(build_config({"truss": {"geometry": "chain"}}))
    assert (chain.beams, chain.vertices, chain.period) == (13, 12, 52)


# --- exact: equal to a brute force ----------------------------------------------------------------------

@pytest.mark.parametrize("geometry", ["warren", "chain"])
def test_the_optimum_of_one_triangle_with_three_hosvs_equals_the_brute_force(geometry):
    """Both say 4 steps (JEM next to the truss): two holders and a connector, and a fourth beam fetched."""
    g = model.Geometry.of(small(3, geometry))
    result = search.solve(g, time_limit=120)
    assert result.exact and result.steps == result.lower_bound
    assert result.steps == brute_force(g, 20) == 4


def test_two_hosvs_can_never_build_a_truss_and_both_searches_prove_it():
    """Every state reachable by two HOSVs is explored: none completes (the first connection needs three)."""
    g = model.Geometry.of(small(2))
    assert brute_force(g, 200) is None
    result = search.solve(g, time_limit=120)
    assert result.steps is None and result.schedule is None and not result.exact


# --- the relaxation's lower bound is proven ------------------------------------------------------------

needs_ortools = pytest.mark.skipif(not relax.available(), reason="OR-Tools is not installed (extra 'optimum')")


@needs_ortools
@pytest.mark.parametrize("seed", range(3))
def test_every_real_complete_schedule_satisfies_the_relaxation(seed):
    """The counts of empty and carrying HOSVs per cell and the connections of real schedules (random
    rollouts that complete, on random worlds: narrow bays, the JEM next to the truss or far) are a
    solution of the relaxation at their steps — if a constraint were not a fact of the world, CP-SAT
    would call one of them infeasible (one did, before a beam taken and fixed in one step was allowed)."""
    rng = random.Random(seed)
    checked = 0
    for _ in range(30):
        config = build_config({
            "hosv": rng.randint(3, 6),
            "truss": {"triangles": rng.randint(1, 3), "geometry": rng.choice(["warren", "chain"])},
            "space": {"bay_capacity": rng.randint(2, 3), "jem_distance": rng.randint(1, 3),
                      "bay_spacing": rng.randint(1, 2)},
            "iteration": {"deadlock_period": rng.randint(6, 20), "max_steps": 80},
        })
        g = model.Geometry.of(config)
        start = model.initial(g)
        for _attempt in range(30):
            steps, moves = upper.playout(g, start, rng, 80, float("inf"))
            if steps < upper.NEVER:
                break
        else:
            continue
        states = [start]
        for joint in moves:
            states.append(model.step(g, states[-1], joint))
        assert states[-1].outcome == "complete" and states[-1].t == steps
        assert relax.check(g, steps, 60, trajectory=states).status == "feasible"
        checked += 1
    assert checked >= 5


@needs_ortools
@pytest.mark.parametrize(("data", "optimum"), [
    ({"hosv": 3, "truss": {"triangles": 1}, **SMALL}, 4),
    ({"hosv": 3, "truss": {"triangles": 1, "geometry": "chain"}, **SMALL}, 4),
    ({"hosv": 4, "truss": {"triangles": 1}, **SMALL}, None),
])
def test_the_relaxation_bound_never_exceeds_the_brute_force_optimum(data, optimum):
    """On one triangle the bound is the brute force's optimum itself: infeasible one step short, feasible at it."""
    g = model.Geometry.of(build_config(data))
    exact = brute_force(g, 20)
    if optimum is not None:
        assert exact == optimum
    bound, verdicts = relax.lower_bound(g, 1, 40, 60)
    assert bound <= exact
    assert bound == exact and verdicts[-1].status == "feasible"
    assert all(v.status == "infeasible" for v in verdicts[:-1])


@needs_ortools
def test_with_and_without_the_relaxation_the_search_proves_the_same_optimum():
    """The relaxation only adds a lower bound: A* alone (its own heuristic, no incumbent) and the full
    solve (relaxation, schedule searches) prove the same optimum on one triangle with the default corridor."""
    for data in ({"hosv": 3, "truss": {"triangles": 1}}, {"hosv": 3, "truss": {"triangles": 1, "geometry": "chain"}}):
        g = model.Geometry.of(build_config(data))
        plain = search.astar(g, None, time.monotonic() + 120)
        relaxed = search.solve(g, 120)
        assert plain.exact and relaxed.exact and plain.steps == relaxed.steps == 7


@needs_ortools
def test_ten_hosvs_need_at_least_eleven_steps_on_the_thirteen_beam_truss():
    """A bound the old heuristic (9) could not reach: nothing completes by 10. The best schedule the
    heuristic searches find in a few seconds is longer, replays, and is no shorter than the bound."""
    config = world_config(build_config({"hosv": 10}))
    g = model.Geometry.of(config)
    assert search.lower_bound(g, model.initial(g)) == 9
    assert relax.check(g, 10, 300).status == "infeasible"
    found = upper.improve(g, model.initial(g), None, time.monotonic() + 10)
    assert found is not None
    steps, moves = found
    assert steps >= 11
    schedule = search.schedule_of(search.path_of(g, moves), g.hosv)
    verify(config, schedule, steps)


# --- the schedule replays in the simulator --------------------------------------------------------------

@pytest.mark.parametrize(("data", "steps"), [
    ({"hosv": 3, "truss": {"triangles": 1}}, 7),
    ({"hosv": 4, "truss": {"triangles": 1}}, 4),
    ({"hosv": 3, "truss": {"triangles": 1, "geometry": "chain"}}, 7),
])
def test_a_scripted_team_following_the_optimal_schedule_completes_in_exactly_its_steps(form, data, steps):
    """The default corridor (JEM two cells away): 7 steps for three HOSVs — one better than the scripted
    builders-and-connector team of tests/test_sim_scripted.py (8) — and 4 for four."""
    config = build_config(data)
    optimum = compute(config, time_limit=120)
    assert (optimum.bound_kind, optimum.steps, optimum.lower_bound) == ("exact", steps, steps)
    episode = replay(config, optimum.schedule, form=form)
    assert episode.outcome is Outcome.COMPLETE and episode.steps == steps
    assert episode.deadlock is None
    assert all(len(row) == steps for row in optimum.schedule)


def test_a_schedule_one_step_short_does_not_complete(form):
    """Cutting the optimal schedule's last step and staying instead leaves the truss unfinished at that step."""
    config = build_config({"hosv": 4, "truss": {"triangles": 1}, "iteration": {"max_steps": 4}})
    optimum = compute(build_config({"hosv": 4, "truss": {"triangles": 1}}), time_limit=60)
    episode = replay(config, [row[:-1] + [0] for row in optimum.schedule], form=form)
    assert episode.outcome is Outcome.STEP_CAP


def test_bounds_when_the_time_limit_comes_first():
    """The default truss with 5 HOSVs in five seconds: labelled bounds, lower below upper, the schedule replays."""
    config = build_config({"hosv": 5})
    optimum = compute(config, time_limit=5.0)
    assert optimum.bound_kind == "upper" and optimum.lower_bound < optimum.steps
    episode = replay(config, optimum.schedule)
    assert episode.outcome is Outcome.COMPLETE and episode.steps == optimum.steps


def test_the_world_fingerprint_ignores_what_cannot_change_the_world():
    a = build_config({"hosv": 5, "learning": {"method": "a", "G": 0.25}, "seed": 9})
    b = build_config({"hosv": 5})
    assert world_config(a).fingerprint() == world_config(b).fingerprint() == b.fingerprint()
    assert world_config(build_config({"hosv": 5, "space": {"bay_capacity": 4}})).fingerprint() != b.fingerprint()


# --- the command ----------------------------------------------------------------------------------------

def test_json_output_has_hosv_steps_bound_and_the_schedule(tmp_path):
    db = tmp_path / "o.db"
    result = runner.invoke(app, ["optimum", "--hosv", "4", "--set", "truss.triangles=1", "--db", str(db),
                                 "--format", "json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert (data["hosv"], data["steps"], data["bound"], data["lower_bound"], data["upper_bound"]) == (4, 4, "exact", 4, 4)
    assert len(data["schedule"]) == 4 and all(len(row) == 4 for row in data["schedule"])
    # one optimal schedule of several: whichever it is, the timeline tells it from the first step
    assert data["timeline"][0].startswith("t0: ") and "takes beam 0" in data["timeline"][0]
    assert not data["reused"]
    again = json.loads(runner.invoke(app, ["optimum", "--hosv", "4", "--set", "truss.triangles=1", "--db", str(db),
                                           "--format", "json"]).output)
    assert again["reused"] and again["schedule"] == data["schedule"]


def test_text_output_says_exact_and_shows_the_schedule(tmp_path):
    result = runner.invoke(app, ["optimum", "--hosv", "4", "--set", "truss.triangles=1", "--no-store"])
    assert result.exit_code == 0, result.output
    assert "optimum: 4 steps (exact)" in result.output
    rows = re.findall(r"^  H(\d): ([SBCR]+)$", result.output, flags=re.M)
    assert [int(h) for h, _ in rows] == [0, 1, 2, 3] and all(len(letters) == 4 for _, letters in rows)
    assert "t4: beam 2 placed" in result.output
    assert not (tmp_path / "truss-des.db").exists()


@pytest.mark.parametrize(("args", "message"), [
    (["--hosv", "2"], "--hosv 2: the optimum is computed for 3 to 20 HOSVs"),
    (["--hosv", "21"], "--hosv 21: the optimum is computed for 3 to 20 HOSVs"),
    (["--hosv", "5", "--geometry", "pratt"], "truss.geometry"),
    (["--hosv", "5", "--time-limit", "0"], "--time-limit 0: give seconds"),
    (["--hosv", "5", "--time-limit", "-3"], "--time-limit -3: give seconds"),
    (["--hosv", "5", "--set", "rules.firing=decision_point"], "every-step firing"),
    (["--hosv", "5", "--set", "truss.triangles=0"], "truss.triangles"),
])
def test_bad_input_is_exit_2_with_a_clear_message_and_nothing_written(tmp_path, args, message):
    db = tmp_path / "never.db"
    result = runner.invoke(app, ["optimum", *args, "--db", str(db)])
    assert result.exit_code == 2, result.output
    assert message in " ".join(result.output.split())
    assert "Traceback" not in result.output
    assert not db.exists()


def test_a_missing_hosv_is_a_usage_error():
    result = runner.invoke(app, ["optimum"])
    assert result.exit_code == 2 and "--hosv" in result.output
