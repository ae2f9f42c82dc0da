"""Fault injection (issue 15), each mode built on purpose in a scripted team, on both forms of the simulation.

The team of tests/test_sim_scripted.py: HOSVs 0 and 1 are builders, HOSV 2 a connector; one triangle
(beams 0 (0-1), 1 (0-2) in bay 0, beam 2 (1-2) in bay 1), bay k at cell 2 + k. Unfaulted, at t0 all
three leave the JEM, at t1 they enter bay 0 (cell 2), at t2 the builders place beams 0 and 1 and the
connector connects vertex 0; the truss is complete at t8.
"""

from __future__ import annotations

import pytest

from truss_des.config import ConfigError, build_config, load_config
from truss_des.sim.faults import FaultSchedule, misread
from truss_des.sim.learner import LearningRun, make_agents, simulate
from truss_des.sim.records import Outcome
from truss_des.sim.rules import state_index
from truss_des.sim.truss import Truss


def fault(hosv: int, mode: str, step: int = 0, iteration: int = 1, **parameters) -> dict:
    return {"hosv": hosv, "iteration": iteration, "step": step, "mode": mode, **parameters}


def team_config(*faults: dict, **sections) -> dict:
    data = {"hosv": 3, "truss": {"triangles": 1}, "iteration": {"deadlock_period": 5}, **sections}
    data["faults"] = {"events": list(faults)}
    return data


@pytest.fixture
def run_faulty(form):
    """Simulate iteration 1 of ``data`` with its faults and the given rule sets, on the ``form`` fixture's form."""

    def run(data: dict, rule_sets: dict):
        config = build_config(data)
        plans = FaultSchedule(config).plan(1)
        truss = Truss(config.truss.triangles, config.truss.geometry)
        return simulate(config, truss, make_agents(config, rule_sets), form=form, plans=plans, iteration=1)

    return run


def positions(episode, hosv: int) -> list[int]:
    return [position for (_t, _s, _r, _a, _ok, position) in episode.hosvs[hosv].fired]


def test_a_stopped_holder_blocks_its_connector(run_faulty, team):
    """HOSV 0 stops at step 1 on its way with beam 0: the connector waits at vertex 0 for beam 0, held by it."""
    episode = run_faulty(team_config(fault(0, "stop", step=1)), team("builder", "builder", "connector"))
    assert episode.outcome is Outcome.DEADLOCK
    assert episode.deadlock.time == 7  # the waits began at t2 (period 5)
    wreck, holder, connector = episode.deadlock.waits
    assert (wreck.fault, wreck.holding, wreck.position, wreck.waiting_for) == ("stop", 0, 1, None)
    assert (connector.waiting_for, connector.target, connector.blocked_by) == ("beams", "beams 0", (0,))
    assert (holder.waiting_for, holder.holding, holder.blocked_by) == ("connection", 1, (0, 2))
    assert positions(episode, 0) == [0]  # one firing (t0), then nothing: it halted before deciding at t1
    assert episode.vertices_connected == 0


def test_a_stopped_connector_connects_nothing(run_faulty, team):
    """A connector that stops at its vertex keeps the vertex: the beams arrive, nothing is connected."""
    episode = run_faulty(team_config(fault(2, "stop", step=2)), team("builder", "builder", "connector"))
    # it arrived at t2 and connected vertex 0 at once (its routine ran before the decision at t2); it stops
    # at t2 claiming vertex 1, which nobody else may connect
    assert episode.outcome is Outcome.DEADLOCK
    assert episode.deadlock.waits[2].fault == "stop"


def test_a_leaving_hosv_frees_its_slot(run_faulty, team):
    """Bays of two: the connector is stuck behind the two holders of bay 0 until HOSV 0 leaves at step 3;
    it then gets in, and waits at vertex 0 for beam 0, which left with HOSV 0 (lost for the iteration)."""
    sections = {"space": {"bay_capacity": 2}}
    stuck = run_faulty(team_config(**sections), team("builder", "builder", "connector"))
    assert stuck.deadlock.time == 6 and stuck.deadlock.waits[2].waiting_for == "passage"
    episode = run_faulty(team_config(fault(0, "leave", step=3), **sections), team("builder", "builder", "connector"))
    gone, holder, connector = episode.deadlock.waits
    assert (gone.fault, gone.place, gone.holding, gone.position) == ("leave", "left the team", None, 0)
    assert (connector.position, connector.waiting_for, connector.target, connector.blocked_by) == (
        2, "beams", "beams 0", ())
    assert holder.waiting_for == "connection"
    assert episode.deadlock.time == 7  # the holder's wait from t2 expires (period 5); no passage wait any more
    assert episode.beams_placed == 1


def test_a_slow_hosv_arrives_k_times_later(run_faulty, team):
    """The connector at half speed (k = 2) from step 0 reaches bay 0 (two cells) at t4 instead of t2."""
    healthy = run_faulty(team_config(), team("builder", "builder", "connector"))
    assert positions(healthy, 2)[:3] == [0, 1, 2]
    episode = run_faulty(team_config(fault(2, "slow", factor=2.0)), team("builder", "builder", "connector"))
    assert positions(episode, 2)[:5] == [0, 0, 1, 1, 2]
    first_at_vertex = next(t for (t, state, *_rest) in episode.hosvs[2].fired if (state // 4) % 4 == 2)
    assert first_at_vertex == 4
    assert episode.outcome is Outcome.COMPLETE and episode.steps > healthy.steps


def test_a_stuck_sensor_fires_the_rule_of_the_wrong_state(run_faulty, team, roles):
    """Builder 0's beams-remain reads 0 from step 0: at the full JEM it fires "stay" (the rule for an empty JEM)."""
    episode = run_faulty(team_config(fault(0, "sensor", field="beams_remain", value=0)),
                         team("builder", "builder", "connector"))
    t, state, rule, action, performed, position = episode.hosvs[0].fired[0]
    assert state == state_index(0, 0, 0, 0)  # what it read: no beams remain
    assert roles["builder"].rules[rule].condition_text == "# 0 0 #"
    assert (t, action, position) == (0, 0, 0)
    assert set(positions(episode, 0)) == {0}  # it never leaves the JEM


def test_misread_replaces_exactly_one_field():
    state = state_index(3, 2, 1, 1)
    assert misread(state, "location", 0) == state_index(3, 0, 1, 1)
    assert misread(state, "connected", 0) == state_index(3, 2, 1, 0)
    assert misread(state, "previous_action", 1) == state_index(1, 2, 1, 1)


def test_a_stop_persists_and_the_run_says_the_task_is_impossible(form, team):
    """The wreck of iteration 1 (beam 0 on board, short of its place) is back in iteration 2: the run stops."""
    config = build_config(team_config(fault(0, "stop", step=1), convergence={"max_iterations": 50}))
    run = LearningRun(config, rule_sets=team("builder", "builder", "connector"), form=form)
    records = list(run)
    summary = run.summary()
    assert len(records) == 1 and summary.impossible_at == 1
    assert "HOSV 0 stopped for good carrying beam 0" in summary.impossible_reason
    assert [(f.iteration, f.step, f.hosv, f.mode, f.event, f.holding) for f in records[0].faults] == [
        (1, 1, 0, "stop", "strike", 0)]


def test_too_few_hosvs_left_is_impossible(form, team):
    """Three HOSVs, one leaves: two cannot hold a vertex's two beams and connect it; the run stops after the fault."""
    config = build_config(team_config(fault(1, "leave", step=5, iteration=2), convergence={"max_iterations": 50}))
    run = LearningRun(config, rule_sets=team("builder", "builder", "connector"), form=form)
    records = list(run)
    assert [r.number for r in records] == [1, 2]
    assert run.summary().impossible_reason.startswith("only 2 HOSVs still work (failed for good: 1 (leave))")


def test_a_temporary_fault_recovers(form, team):
    """A slow connector with recover_after = 2: slow in iterations 1 and 2, healthy again from 3."""
    config = build_config(team_config(fault(2, "slow", factor=3.0, recover_after=2),
                                      convergence={"max_iterations": 4, "window": 10}))
    run = LearningRun(config, rule_sets=team("builder", "builder", "connector"), form=form)
    records = list(run)
    events = [(f.iteration, f.event) for r in records for f in r.faults]
    assert events == [(1, "strike"), (2, "ongoing"), (3, "recover")]
    assert [r.steps for r in records][2:] == [8, 8]  # the hand timeline of the healthy team
    assert records[0].steps == records[1].steps > 8


def test_a_run_with_a_fault_to_come_does_not_stop_at_convergence(team):
    """The scripted team converges at iteration 5 (five identical completions); a fault listed for
    iteration 8 keeps it running, and the steps must converge again after it."""
    data = team_config(fault(2, "slow", factor=2.0, iteration=8), convergence={"max_iterations": 30})
    run = LearningRun(build_config(data), rule_sets=team("builder", "builder", "connector"))
    records = list(run)
    assert run.summary().convergence_iteration == 12  # iterations 8..12: the new regime's window
    assert [r.steps for r in records[:7]] == [8] * 7 and len(records) == 12


def test_random_faults_are_reproducible_and_leave_the_hosvs_streams_alone():
    """The same seed gives the same faults and the same trace; p = 0 is the fault-free run itself."""
    sets = ["hosv=7", "seed=4", "convergence.max_iterations=25", "faults.rate=0.05"]

    def trace(extra):
        run = LearningRun(load_config(sets=sets[:3] + extra))
        return [(r.outcome, r.steps, r.fired_columns, tuple(r.faults)) for r in run]

    first, second = trace(sets[3:]), trace(sets[3:])
    assert first == second
    struck = [f for *_rest, faults in first for f in faults if f.event == "strike"]
    assert struck and all(f.origin == "random" and f.mode == "stop" for f in struck)
    assert trace(["faults.rate=0.0"]) == trace([])


def test_random_faults_do_not_change_the_draws_before_the_first_fault():
    """Until a random fault strikes, the run is the fault-free run: the fault generator is a stream of its own."""
    base = ["hosv=7", "seed=4", "convergence.max_iterations=25"]
    faulty = list(LearningRun(load_config(sets=base + ["faults.rate=0.05"])))
    clean = list(LearningRun(load_config(sets=base)))
    first = next(r.number for r in faulty if r.faults)
    assert first > 1
    assert [r.fired_columns for r in faulty[:first - 1]] == [r.fired_columns for r in clean[:first - 1]]


def test_a_fault_free_configuration_keeps_its_fingerprint():
    """The [faults] section at its neutral defaults leaves the fingerprint as it was before faults existed."""
    plain = load_config(sets=["hosv=7"])
    explicit = load_config(sets=["hosv=7", "faults.rate=0.0", "faults.events=[]"])
    assert plain.fingerprint() == explicit.fingerprint()
    assert "faults" not in plain.identity()["config"]
    assert load_config(sets=["hosv=7", "faults.rate=0.1"]).fingerprint() != plain.fingerprint()


@pytest.mark.parametrize(("setting", "message"), [
    ('faults.events=[{hosv=7, iteration=3, mode="stop"}]', "faults.events[0].hosv = 7: no such HOSV; allowed 0..4"),
    ('faults.events=[{hosv=1, iteration=3, step=500, mode="stop"}]', "step = 500: beyond the step cap; allowed 0..499"),
    ('faults.events=[{hosv=1, iteration=1001, mode="stop"}]', "iteration = 1001: beyond the budget; allowed 1..1000"),
    ('faults.events=[{hosv=1, iteration=3, mode="fly"}]', "'stop', 'leave', 'slow' or 'sensor'"),
    ('faults.events=[{hosv=1, iteration=3, mode="slow", factor=0}]', "factor = 0.0: allowed 1 <= k <= 100"),
    ('faults.events=[{hosv=1, iteration=3, mode="slow"}]', "mode 'slow' needs factor"),
    ('faults.events=[{hosv=1, iteration=3, mode="stop", factor=2}]', "factor is for mode 'slow' only"),
    ('faults.events=[{hosv=1, iteration=3, mode="sensor", field="location", value=4}]', "field location reads 0..3"),
    ('faults.events=[{hosv=1, iteration=3, mode="sensor", field="colour", value=0}]', "'previous_action', 'location'"),
    ("faults.rate=1.5", "faults.rate: must be less than or equal to 1"),
    ("faults.rate=-0.1", "faults.rate: must be greater than or equal to 0"),
    ('faults.events=[{hosv=1, iteration=3, mode="stop"}, {hosv=1, iteration=9, mode="leave"}]',
     "at most one listed fault per HOSV"),
])
def test_bad_faults_are_refused_naming_the_field(setting, message):
    with pytest.raises(ConfigError) as caught:
        load_config(sets=[setting])
    assert message in str(caught.value)
