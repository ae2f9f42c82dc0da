"""Issue 12's learning readings, each against a case worked out by hand.

* ``learning.positive_on = "stock_empty"`` (§3.2.2): the positive reward at the exact firing;
* ``learning.zero_strength = "stay_if_choice"`` (§2.1): only a real choice all at 0 is absorbing;
* ``learning.floor`` and an honest roulette with clipping off;
* ``learning.learner = "none"``: untrained play changes no strength;
* frozen runs: detected, stopped and stored at the iteration they froze;
* validation of the new fields, and defaults that leave a run as it was without them.

Timelines use the scripted roles of ``conftest.py``; one triangle (beams 0, 1 in bay 0 at cell 2,
beam 2 in bay 1 at cell 3; three beams at the JEM), see ``test_sim_scripted.py`` for the walk-through.
"""

from __future__ import annotations

import sqlite3

import pytest

from truss_des.config import ConfigError, build_config
from truss_des.db.store import open_store
from truss_des.runner import execute
from truss_des.sim.agent import Agent
from truss_des.sim.learner import LearningRun, learn, make_agents, reinforce
from truss_des.sim.learning import apply_updates, clipped, deadlock_deltas
from truss_des.sim.records import Outcome, expand_states, fired_rules

ONE_TRIANGLE = {"truss": {"triangles": 1}}


def by_hosv(fired, hosv):
    return [f for f in fired if f.hosv == hosv]


# --- 1. positive_on = "stock_empty" -----------------------------------------------------------------


def test_stock_empty_rewards_the_firings_before_the_hosv_finds_the_jem_empty(run_once, team):
    """Builders 0, 1 and a connector (8 steps). H1 comes back at t4 right after H0 took the last beam:
    its 5th firing (t4) is the first that senses "at the JEM, no beams remain". Its firings 1-4 (t0-t3:
    bring, continue, go back, continue) get Eq. 1 (+1 each); firings 5-8 (stays at the JEM) are a new
    sequence, which the completion at t8 does not reward again. H0 and H2 never find the JEM empty and
    are rewarded as at completion: +1 on all 8 firings."""
    data = {"hosv": 3, **ONE_TRIANGLE, "learning": {"positive_on": "stock_empty"}}
    episode = run_once(data, team("builder", "builder", "connector"))
    assert episode.outcome is Outcome.COMPLETE and episode.steps == 8
    fired = fired_rules(expand_states(reinforce(build_config(data), episode)))
    h1 = by_hosv(fired, 1)
    assert [(f.time, f.location, f.beams_remain) for f in h1][3:5] == [(3, 3, 1), (4, 0, 0)]
    assert [f.delta for f in h1] == [1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    # rules 0, 1, 3, 4 rise to 1 (clipped); the stay-at-the-empty-JEM rule 5 keeps 0.5 over its four firings
    assert [(f.rule_id, f.strength_before, f.strength_after) for f in h1] == [
        (0, 0.5, 1.0), (1, 0.5, 1.0), (3, 0.5, 1.0), (4, 0.5, 1.0),
        (5, 0.5, 0.5), (5, 0.5, 0.5), (5, 0.5, 0.5), (5, 0.5, 0.5)]
    for hosv in (0, 2):
        assert [f.delta for f in by_hosv(fired, hosv)] == [1.0] * 8


def test_stock_empty_then_deadlock_applies_the_method_to_the_remainder_only(run_once, team):
    """Builders 0, 1 and an idle connector (stays at vertex 0 once it is connected), period 5, method (c).

    t4: H0 takes the last beam, H1 finds the JEM empty (its 5th firing) and stays there. H0 places beam 2
    at t7 and waits for vertex 1, which nobody connects: deadlock at t12, 12 firings each (t0-t11).
    H1: firings 1-4 get +1; firings 5-12 are a sequence of n = 8 with Eq. 4, -G^(8-i) for i = 1..8.
    H0 and H2 never find the JEM empty: Eq. 4 over all 12 firings."""
    data = {"hosv": 3, **ONE_TRIANGLE, "iteration": {"deadlock_period": 5},
            "learning": {"method": "c", "positive_on": "stock_empty"}}
    episode = run_once(data, team("builder", "builder", "idle_connector"))
    assert episode.outcome is Outcome.DEADLOCK and episode.steps == 12
    fired = fired_rules(expand_states(reinforce(build_config(data), episode)))
    h1 = by_hosv(fired, 1)
    assert [f.delta for f in h1] == [1.0] * 4 + [-1 / 128, -1 / 64, -1 / 32, -1 / 16, -1 / 8, -1 / 4, -1 / 2, -1.0]
    # the stay rule 5: 0.5 - 1/128 - 1/64 - 1/32 - 1/16 - 1/8 = 33/128; - 1/4 = 1/128; - 1/2 -> 0; - 1 -> 0
    assert [f.strength_after for f in h1[4:]] == [0.4921875, 0.4765625, 0.4453125, 0.3828125, 0.2578125,
                                                 0.0078125, 0.0, 0.0]
    assert [f.strength_before for f in h1[5:]] == [f.strength_after for f in h1[4:-1]]
    for hosv in (0, 2):
        assert [f.delta for f in by_hosv(fired, hosv)] == deadlock_deltas("c", 12, 1.0, 0.5)


def test_an_hosv_that_finds_the_jem_empty_at_its_first_firing_gets_no_positive_reward(run_once, team):
    """Three builders take the three beams at t0; the homebody, deciding after them at t0, finds the JEM
    empty at its very first firing: nothing came before, so its whole sequence is the remainder (method a)."""
    data = {"hosv": 4, **ONE_TRIANGLE, "iteration": {"deadlock_period": 5},
            "learning": {"method": "a", "positive_on": "stock_empty"}}
    episode = run_once(data, team("builder", "builder", "builder", "homebody"))
    assert episode.outcome is Outcome.DEADLOCK
    home = by_hosv(fired_rules(expand_states(reinforce(build_config(data), episode))), 3)
    assert (home[0].time, home[0].location, home[0].beams_remain) == (0, 0, 0)
    assert [f.delta for f in home] == [-1.0] * len(home)


# --- 2. zero_strength = "stay_if_choice" ----------------------------------------------------------


def zero_agent(rule_set, rules, zero_strength):
    config = build_config({"hosv": 1, "learning": {"zero_strength": zero_strength}})
    return make_agents(config, {0: rule_set("r", rules, [0.0] * len(rules))})[0]


STATE_AT_JEM = ((0 * 4 + 0) * 2 + 1) * 2 + 0  # previous action 0, at the JEM, beams remain, not connected


@pytest.mark.parametrize(("zero_strength", "single", "plural_draws"),
                         [("uniform", 0, 1), ("stay", None, 0), ("stay_if_choice", 0, 0)])
def test_zero_strength_single_and_plural_candidates(rule_set, zero_strength, single, plural_draws):
    """A single matching rule at 0 fires unless 'stay'; two matching rules both at 0 stay unless
    'uniform' (which draws one uniformly: one random number)."""
    one = zero_agent(rule_set, [("# 0 # #", 1)], zero_strength)
    assert one.choose(STATE_AT_JEM) == single and one.draws == 0
    two = zero_agent(rule_set, [("# 0 1 #", 1), ("# 0 1 #", 2)], zero_strength)
    chosen = two.choose(STATE_AT_JEM)
    assert two.draws == plural_draws
    assert (chosen is None) == (zero_strength != "uniform")


@pytest.mark.parametrize("firing", ["every_step", "decision_point"])
def test_stay_if_choice_in_a_run_fires_the_lone_rule_and_absorbs_the_choice(run_once, rule_set, firing):
    """In both firing modes (the every-step loop writes the single-candidate case out): HOSV 0's only
    rule at the JEM, at strength 0, fires (it takes beam 0); HOSV 1's two rules at the JEM, both at 0,
    leave it staying without firing (rule NULL, action 0)."""
    lone = rule_set("lone", [("# 0 1 #", 1), ("1 3 # #", 1), ("# 1 # #", 0)], [0.0, 0.5, 0.5])
    torn = rule_set("torn", [("# 0 # #", 1), ("# 0 # #", 2)], [0.0, 0.0])
    data = {"hosv": 2, **ONE_TRIANGLE, "iteration": {"max_steps": 6},
            "learning": {"zero_strength": "stay_if_choice"}, "rules": {"firing": firing}}
    episode = run_once(data, {0: lone, 1: torn})
    first = {h.id: h.fired[0] for h in episode.hosvs}
    assert first[0][2:5] == (0, 1, True)  # rule 0, action 1, performed
    assert {f[2] for f in episode.hosvs[1].fired} == {None}
    assert episode.hosvs[1].agent.draws == 0


def test_audit_roulette_follows_stay_if_choice():
    """`truss-des audit`'s probabilities: a lone rule at 0 fires (1.0), two rules at 0 stay (0, 0)."""
    from truss_des.audit.explain import roulette

    assert roulette([0.0], "stay_if_choice") == [1.0] and roulette([0.0], "stay") == [0.0]
    assert roulette([0.0, 0.0], "stay_if_choice") == [0.0, 0.0]


# --- 4. strength floor, honest roulette without clipping ------------------------------------------


def test_a_rule_penalised_many_times_stays_at_the_floor():
    """With floor 0.1, five penalties of -1 leave the rule at 0.1, clipped or not."""
    for clip in (True, False):
        strengths = [0.5]
        pairs = apply_updates(strengths, [0] * 5, [-1.0] * 5, clip, 0.1)
        assert pairs == [(0.5, 0.1)] + [(0.1, 0.1)] * 4 and strengths == [0.1]
    assert clipped(-3.0, True, 0.1) == clipped(-3.0, False, 0.1) == 0.1
    assert clipped(1.5, True, 0.1) == 1.0 and clipped(1.5, False, 0.1) == 1.5


def test_floor_in_a_run_keeps_the_stay_rule_alive(run_once, team):
    """Two builders deadlock (period 5, method c, as in test_sim_learning): the stay rule fired five
    times goes 0.4375, 0.3125, then 0.0625 -> floor 0.1, and stays at 0.1 (0 without the floor)."""
    data = {"hosv": 2, **ONE_TRIANGLE, "iteration": {"deadlock_period": 5},
            "learning": {"method": "c", "floor": 0.1}}
    episode = run_once(data, team("builder", "builder"))
    mine = by_hosv(fired_rules(expand_states(reinforce(build_config(data), episode))), 0)
    assert [f.strength_after for f in mine] == [0.484375, 0.46875, 0.4375, 0.3125, 0.1, 0.1, 0.1]


def test_without_clipping_strengths_have_no_ceiling_and_never_go_negative(team):
    """clip = false: a completion adds R above 1, deadlock penalties stop at 0 (the floor), every agent
    strength stays >= 0 over a whole default run."""
    coop = LearningRun(build_config({"hosv": 3, **ONE_TRIANGLE, "learning": {"clip": False, "floor": 0.0},
                                     "convergence": {"max_iterations": 2}}),
                       rule_sets=team("builder", "builder", "connector"))
    records = list(coop)
    assert all(f.strength_after == f.strength_before + 1.0 for f in records[1].fired)
    # H0 per iteration (t0-t7): bring x2 (rule 0), continue x3 (rule 1), go back x2 (3), continue back x1 (4);
    # +1 per firing, two iterations, no ceiling: 0.5 + 4, 0.5 + 6, -, 0.5 + 4, 0.5 + 2, - (rules 2, 5 unused)
    assert coop.agents[0].strengths == [4.5, 6.5, 0.5, 4.5, 2.5, 0.5]
    _, summary = learn(build_config({"hosv": 5, "seed": 1, "learning": {"clip": False, "floor": 0.0, "method": "a"},
                                     "convergence": {"max_iterations": 15}}))
    assert summary.deadlocks_by_kind and min(r.final_strength for r in summary.rules) == 0.0


def test_roulette_without_clipping_is_proportional_to_strength(rule_set):
    """Strengths 3 and 1 (possible only without a ceiling): a draw u picks rule 0 iff u * 4 < 3."""
    config = build_config({"hosv": 1, "learning": {"clip": False, "floor": 0.0}})
    agent: Agent = make_agents(config, {0: rule_set("two", [("# 0 1 #", 1), ("# 0 1 #", 2)])})[0]
    agent.strengths[:] = [3.0, 1.0]
    agent._draws, agent._next = [0.0, 0.7499, 0.7501, 0.9999], 0
    assert [agent.choose(STATE_AT_JEM) for _ in range(4)] == [0, 0, 1, 1]


# --- 5. untrained play ----------------------------------------------------------------------------


def test_untrained_play_changes_no_strength_over_a_whole_run():
    """learner = none on the default rule set: every fired rule stored with delta 0 and before = after =
    the initial 0.5; every final strength is its initial one; the method is ignored (a and e run alike)."""
    runs = {}
    for method in ("a", "e"):
        config = build_config({"hosv": 5, "seed": 4, "learning": {"learner": "none", "method": method},
                               "convergence": {"max_iterations": 12}})
        runs[method] = learn(config)
    records, summary = runs["a"]
    assert len(records) == 12 and summary.deadlocks_by_kind
    for record in records:
        fired = record.fired
        assert all(f.delta == 0.0 for f in fired)
        assert all(f.strength_before == f.strength_after == 0.5 for f in fired if f.rule_id is not None)
    assert all(r.final_strength == r.initial_strength == 0.5 for r in summary.rules)
    other, other_summary = runs["e"]
    assert [r.fired_columns for r in records] == [r.fired_columns for r in other]
    assert summary == other_summary


# --- 6. frozen runs -------------------------------------------------------------------------------

FROZEN = {"hosv": 2, **ONE_TRIANGLE, "iteration": {"deadlock_period": 5, "max_steps": 20},
          "learning": {"method": "a", "zero_strength": "stay"}, "convergence": {"max_iterations": 50}}


def test_a_run_that_reaches_an_absorbing_state_is_stopped_at_the_iteration_it_froze(team):
    """Two builders, method (a), zero_strength = stay. Iteration 1: deadlock (a) at t7; -1 on every fired
    rule sends bring, continue and stay to 0. Iteration 2: the only rule at the JEM is at 0, so both stay
    without firing until the step cap (t20): no draw, no strength change, not completed. Iteration 3
    would be the same: the run is frozen at 2 and stops there, out of a budget of 50."""
    run = LearningRun(build_config(FROZEN), rule_sets=team("builder", "builder"))
    records = list(run)
    assert [r.outcome for r in records] == [Outcome.DEADLOCK, Outcome.STEP_CAP]
    assert {f.rule_id for f in records[1].fired} == {None}
    summary = run.summary()
    assert (summary.frozen_at, summary.iterations, summary.converged) == (2, 2, False)
    assert "frozen_at=2" in repr(summary)


def test_untrained_play_with_a_deterministic_team_freezes_at_once(team):
    """learner = none and scripted roles (one candidate everywhere): iteration 1 already repeats forever."""
    data = {**FROZEN, "learning": {"learner": "none"}}
    run = LearningRun(build_config(data), rule_sets=team("builder", "builder"))
    assert len(list(run)) == 1 and run.summary().frozen_at == 1


def test_uniform_deadlock_repeating_at_zero_strength_freezes_and_completion_does_not(team):
    """zero_strength = uniform: iteration 2 repeats iteration 1's deadlock with the rules at 0 (clipping
    keeps them there): frozen at 2. A scripted team that completes converges instead (frozen_at None)."""
    data = {**FROZEN, "learning": {"method": "a"}}
    run = LearningRun(build_config(data), rule_sets=team("builder", "builder"))
    assert [r.outcome for r in run] == [Outcome.DEADLOCK, Outcome.DEADLOCK] and run.frozen_at == 2
    coop = LearningRun(build_config({"hosv": 3, **ONE_TRIANGLE, "convergence": {"max_iterations": 20}}),
                       rule_sets=team("builder", "builder", "connector"))
    list(coop)
    assert coop.summary().converged and coop.summary().frozen_at is None


BUILDER_FILE = """name = "builder"
[[rules]]
condition = "# 0 1 #"
action = 1
[[rules]]
condition = "1 3 # #"
action = 1
[[rules]]
condition = "# 1 # 0"
action = 0
[[rules]]
condition = "# 1 # 1"
action = 3
[[rules]]
condition = "3 3 # #"
action = 3
[[rules]]
condition = "# 0 0 #"
action = 0
"""


def test_frozen_at_is_stored_in_a_real_sqlite_file(tmp_path):
    """The frozen run of above, from a rule file through the store: runs.frozen_at = 2, iterations = 2,
    two iteration rows, and the run_summary view shows it; a run that never froze stores NULL."""
    rules = tmp_path / "builder.toml"
    rules.write_text(BUILDER_FILE)
    db = tmp_path / "frozen.db"
    with open_store(db) as store:
        frozen = execute(build_config({**FROZEN, "rules": {"rule_set": str(rules)}}), store)
        plain = execute(build_config({"hosv": 5, "convergence": {"max_iterations": 3}}), store)
    assert frozen.summary.frozen_at == 2
    with sqlite3.connect(db) as connection:
        stored = connection.execute("SELECT id, frozen_at, iterations, converged, status FROM runs ORDER BY id").fetchall()
        view = connection.execute("SELECT run_id, frozen_at FROM run_summary ORDER BY run_id").fetchall()
        kept = connection.execute("SELECT COUNT(*) FROM iterations WHERE run_id = ?", (frozen.run_id,)).fetchone()
    assert stored == [(frozen.run_id, 2, 2, 0, "complete"), (plain.run_id, None, 3, 0, "complete")]
    assert view == [(frozen.run_id, 2), (plain.run_id, None)]
    assert kept == (2,)


def test_run_command_shows_where_a_run_froze(tmp_path):
    """`truss-des run` says the run froze, and at which iteration, instead of "budget exhausted"."""
    from typer.testing import CliRunner

    from truss_des.cli.main import app

    rules = tmp_path / "builder.toml"
    rules.write_text(BUILDER_FILE)
    sets = ["hosv=2", "truss.triangles=1", "iteration.deadlock_period=5", "iteration.max_steps=20",
            'learning.method="a"', 'learning.zero_strength="stay"', f'rules.rule_set="{rules}"']
    args = ["run", "--no-store", "--quiet"] + [part for s in sets for part in ("--set", s)]
    result = CliRunner().invoke(app, args, env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert "frozen at iteration 2" in result.output and "budget exhausted" not in result.output


# --- validation and defaults ---------------------------------------------------------------------


@pytest.mark.parametrize(("learning", "field"), [
    ({"positive_on": "stock"}, "learning.positive_on"),
    ({"zero_strength": "plural"}, "learning.zero_strength"),
    ({"learner": "sarsa"}, "learning.learner"),
    ({"floor": -0.1}, "learning.floor"),
    ({"clip": False}, "learning.clip = false needs learning.floor"),
    ({"floor": 1.0}, "learning.floor"),
    ({"floor": "0.1"}, "learning.floor"),
    ({"floor": 0.3, "initial_strength": 0.2}, "learning.floor (0.3) must not exceed learning.initial_strength"),
])
def test_bad_values_of_the_new_fields_are_refused_with_what_is_allowed(learning, field):
    with pytest.raises(ConfigError, match=field.replace("(", r"\(").replace(")", r"\)")):
        build_config({"learning": learning})


def test_a_rule_file_strength_below_the_floor_is_refused(rule_set):
    """A rule set that starts a rule below learning.floor is an error naming the HOSV and the floor."""
    config = build_config({"hosv": 2, "learning": {"floor": 0.2}})
    with pytest.raises(ConfigError, match="HOSV 1 .* below learning.floor = 0.2"):
        make_agents(config, {1: rule_set("low", [("# # # #", 0)], [0.1])})


@pytest.mark.parametrize(("field", "default"), [("positive_on", "complete"), ("zero_strength", "uniform"),
                                                ("floor", None), ("learner", "profit-sharing")])
def test_each_new_field_at_its_default_runs_as_if_it_were_left_out(field, default):
    """Same records, same summary (final strengths included), same fingerprint."""
    base = {"hosv": 5, "seed": 2, "convergence": {"max_iterations": 12}}
    explicit = build_config({**base, "learning": {field: default}})
    assert explicit.fingerprint() == build_config(base).fingerprint()
    left_out, with_default = learn(build_config(base)), learn(explicit)
    assert [(r.outcome, r.steps, r.fired_columns, r.deadlock) for r in left_out[0]] == [
        (r.outcome, r.steps, r.fired_columns, r.deadlock) for r in with_default[0]]
    assert left_out[1] == with_default[1]


@pytest.mark.parametrize("backend", ["sqlite", "postgresql"])
def test_migration_0003_goes_down_to_0002_and_up_again(tmp_path, request, backend):
    """0003 adds runs.frozen_at and shows it in run_summary; its downgrade restores 0002's table and view
    with the rows kept, and upgrading again gives NULL (a run stored before 0003 has no frozen_at)."""
    from alembic import command
    from db_support import backend_url
    from sqlalchemy import create_engine, inspect, text

    from truss_des.db import migrate

    url = backend_url(backend, tmp_path, request)
    rules = tmp_path / "builder.toml"
    rules.write_text(BUILDER_FILE)
    with open_store(url) as store:
        execute(build_config({**FROZEN, "rules": {"rule_set": str(rules)}}), store)
    engine = create_engine(url)
    try:
        with engine.connect() as connection:
            assert connection.execute(text("SELECT frozen_at FROM run_summary")).scalar_one() == 2
            command.downgrade(migrate.alembic_config(connection), "0002")
            connection.commit()
            assert "frozen_at" not in {c["name"] for c in inspect(connection).get_columns("runs")}
            assert connection.execute(text("SELECT iterations, stored_iterations FROM run_summary")).one() == (2, 2)
            migrate.upgrade(connection, "0003")
            assert connection.execute(text("SELECT frozen_at, iterations FROM run_summary")).one() == (None, 2)
    finally:
        engine.dispose()
