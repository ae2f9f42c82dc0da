"""The Q-learning baseline (``learning.learner = "q-learning"``, docs/model.md open choice 13).

The update and the selection as pure functions against values computed by hand on a two-state toy; the
schedule; then whole runs: both forms of the simulation agree, the same seed gives the same trace, the
stored rows re-derive from the stored states by replaying the update, and bad values are refused.
"""

from __future__ import annotations

import sqlite3

import pytest

from truss_des.config import FINGERPRINT_NEUTRAL_DEFAULTS, ConfigError, build_config
from truss_des.db.store import open_store
from truss_des.runner import execute
from truss_des.sim.agent import QAgent
from truss_des.sim.learner import LearningRun, learn, make_agents
from truss_des.sim.qlearning import epsilon_at, epsilon_greedy, q_delta, replay, state_value, td_target
from truss_des.sim.records import Outcome
from truss_des.sim.rules import state_index

# the two-state toy: state A = 0 has two rules (0: action 1, 1: action 2), state B = 1 one rule (2: stay)
A, B = 0, 1
TABLE = ((0, 1), (2,))


def draws(*values: float):
    """A scripted U[0, 1) source that fails if asked for more draws than given."""
    items = iter(values)
    return lambda: next(items)


# --- the update, by hand ----------------------------------------------------------------------------------


def test_the_one_step_target_and_delta():
    assert td_target(1.0, 0.5, None) == 1.0  # terminal: the reward alone
    assert td_target(0.0, 0.5, 0.75) == 0.375
    assert td_target(-0.25, 0.5, 0.5) == 0.0
    assert q_delta(0.5, 1.0, 0.5) == 0.25
    assert state_value([0.25, 0.75, -1.0], (0, 1)) == 0.75
    assert state_value([0.25, 0.75, -1.0], (2,)) == -1.0
    assert state_value([0.25], ()) == 0.0  # no matching rule: the HOSV stays, worth 0


def test_two_iterations_of_the_toy_by_hand():
    """alpha = gamma = 0.5, A -> B -> B, then completion (+1).
    Iteration 1: only the last firing learns: Q2 = 0 + 0.5 (1 - 0) = 0.5.
    Iteration 2: Q0 += 0.5 (0.5 * 0.5 - 0) = 0.125; Q2 += 0.5 (0.5 * 0.5 - 0.5) = -0.125 -> 0.375;
    then Q2 += 0.5 (1 - 0.375) = 0.3125 -> 0.6875."""
    q = [0.0, 0.0, 0.0]
    rules, states = [0, 2, 2], [A, B, B]
    assert replay(q, rules, states, TABLE, 1.0, 0.5, 0.5) == ([0.0, 0.0, 0.0], [0.0, 0.0, 0.5], [0.0, 0.0, 0.5])
    assert q == [0.0, 0.0, 0.5]
    before, deltas, after = replay(q, rules, states, TABLE, 1.0, 0.5, 0.5)
    assert (before, deltas, after) == ([0.0, 0.5, 0.375], [0.125, -0.125, 0.3125], [0.125, 0.375, 0.6875])
    assert q == [0.125, 0.0, 0.6875]


def test_a_deadlock_a_step_reward_and_the_max_over_the_next_state():
    """B -> A, deadlock (-1), step reward -0.25, alpha = gamma = 0.5, Q = [0.25, 0.75, 0]:
    firing 1 (rule 2): target = -0.25 + 0.5 * max(0.25, 0.75) = 0.125, delta = 0.0625;
    firing 2 (rule 1, the last): target = -1, delta = 0.5 (-1 - 0.75) = -0.875 -> -0.125."""
    q = [0.25, 0.75, 0.0]
    result = replay(q, [2, 1], [B, A], TABLE, -1.0, 0.5, 0.5, step_reward=-0.25)
    assert result == ([0.0, 0.75], [0.0625, -0.875], [0.0625, -0.125])
    assert q == [0.25, -0.125, 0.0625]


def test_a_truncated_iteration_leaves_its_last_firing_and_a_firing_without_a_rule_untouched():
    q = [0.0, 0.0, 0.5]
    before, deltas, after = replay(q, [0, None, 2], [A, B, B], TABLE, None, 0.5, 0.5)
    assert (before, deltas, after) == ([0.0, 0.0, 0.5], [0.125, 0.0, 0.0], [0.125, 0.0, 0.5])
    assert q == [0.125, 0.0, 0.5]


# --- selection and schedule -------------------------------------------------------------------------------


def test_epsilon_greedy_explores_exploits_and_breaks_ties_with_the_hosvs_draws():
    q = [0.2, 0.7, 0.0]
    assert epsilon_greedy(q, (0, 1), 0.1, draws(0.5)) == 1  # 0.5 >= epsilon: greedy
    assert epsilon_greedy(q, (0, 1), 0.1, draws(0.05, 0.2)) == 0  # explore, then uniform: int(0.2 * 2) = 0
    assert epsilon_greedy(q, (0, 1), 0.0, draws()) == 1  # epsilon 0: no draw at all
    assert epsilon_greedy(q, (2,), 0.9, draws()) == 2  # one candidate: no draw, whatever its value
    assert epsilon_greedy([-1.0], (0,), 0.0, draws()) == 0  # fires even with a negative value
    assert epsilon_greedy(q, (), 0.5, draws()) is None
    assert epsilon_greedy([0.3, 0.3], (0, 1), 0.1, draws(0.5, 0.6)) == 1  # a tie: one more draw, int(0.6 * 2)
    assert epsilon_greedy([0.3, 0.3], (0, 1), 0.1, draws(0.5, 0.4)) == 0


def test_the_epsilon_schedule():
    assert epsilon_at(1, 0.1, 0.5, 0.0) == 0.1
    assert epsilon_at(3, 0.1, 0.5, 0.0) == 0.1 * 0.25
    assert epsilon_at(3, 0.1, 0.5, 0.05) == 0.05
    assert epsilon_at(1000, 0.2, 1.0, 0.0) == 0.2


def test_a_learning_run_sets_each_iterations_epsilon_on_every_agent():
    config = build_config({"hosv": 3, "learning": {"learner": "q-learning", "q_epsilon": 0.5,
                                                   "q_epsilon_decay": 0.5}})
    run = LearningRun(config)
    assert all(isinstance(agent, QAgent) and agent.epsilon == 0.5 for agent in run.agents)
    run.step()
    run.step()
    assert [agent.epsilon for agent in run.agents] == [0.25] * 3


def test_every_q_value_starts_at_q_initial_whatever_the_rule_file_says(rule_set):
    config = build_config({"hosv": 2, "learning": {"learner": "q-learning", "q_initial": -0.5}})
    agents = make_agents(config, {1: rule_set("primed", [("# 0 1 #", 1), ("# 0 1 #", 2)], [0.9, 0.1])})
    assert agents[1].strengths == [-0.5, -0.5] and agents[1].initial == [-0.5, -0.5]
    assert set(agents[0].strengths) == {-0.5}


# --- whole runs -------------------------------------------------------------------------------------------

Q = {"learner": "q-learning"}


@pytest.mark.parametrize("firing", ["every_step", "decision_point"])
def test_same_seed_same_trace_and_both_forms_agree(firing):
    """Two runs of one configuration give identical records and summaries, on either form."""
    config = build_config({"hosv": 6, "seed": 11, "learning": Q, "rules": {"firing": firing},
                           "convergence": {"max_iterations": 30}})
    fast, again, plain = learn(config), learn(config), learn(config, form="reference")
    assert fast[1].iterations == 30 or fast[1].converged
    for other in (again, plain):
        assert [(r.outcome, r.steps, r.fired_columns, r.deadlock) for r in fast[0]] == [
            (r.outcome, r.steps, r.fired_columns, r.deadlock) for r in other[0]]
        assert fast[1] == other[1]


def test_q_learning_learns_something_and_its_rows_add_up(form):
    """Every stored after = before + delta exactly; values stay within [-R, R] (no step reward, Q0 = 0);
    the final values are the last afters; at least one value moved."""
    config = build_config({"hosv": 5, "seed": 2, "learning": Q, "convergence": {"max_iterations": 20}})
    run = LearningRun(config, form=form)
    last: dict[tuple[int, int], float] = {}
    moved = False
    for record in run:
        for f in record.fired:
            if f.rule_id is None:
                assert (f.strength_before, f.delta, f.strength_after) == (0.0, 0.0, 0.0)
                continue
            assert f.strength_after == f.strength_before + f.delta
            assert -1.0 <= f.strength_after <= 1.0
            assert last.get((f.hosv, f.rule_id), 0.0) == f.strength_before
            last[(f.hosv, f.rule_id)] = f.strength_after
            moved |= f.delta != 0.0
    assert moved
    for rule in run.summary().rules:
        assert rule.initial_strength == 0.0
        assert rule.final_strength == last.get((rule.hosv, rule.rule_id), 0.0)


def test_a_stored_q_learning_run_replays_from_its_rows(tmp_path):
    """From the database alone: replaying the update over the stored (rule, state) sequences, iteration by
    iteration from the stored initial values, gives every stored before, delta and after, and the stored
    final values; counts, fingerprint and learner are stored as for profit sharing."""
    db = tmp_path / "q.db"
    config = build_config({"hosv": 5, "seed": 3, "learning": Q, "convergence": {"max_iterations": 15}})
    records, summary = learn(config)
    with open_store(db) as store:
        result = execute(config, store)
    with sqlite3.connect(db) as c:
        (fingerprint, learner, iterations), = c.execute(
            "SELECT config_fingerprint, json_extract(config, '$.learning.learner'), iterations FROM runs")
        assert (fingerprint, learner, iterations) == (config.fingerprint(), "q-learning", summary.iterations)
        assert c.execute("SELECT COUNT(*) FROM fired_rules").fetchone()[0] == sum(r.fired_count for r in records)
        rules = c.execute("SELECT hosv, rule_id, initial_strength, final_strength FROM rules").fetchall()
        outcomes = dict(c.execute("SELECT number, outcome FROM iterations WHERE run_id = ?", (result.run_id,)))
        fired = c.execute("SELECT iteration, hosv, rule_id, previous_action, location, beams_remain, connected,"
                          " strength_before, delta, strength_after FROM fired_rules ORDER BY iteration, hosv, order_i"
                          ).fetchall()
    learning = config.learning
    table = make_agents(config)[0].table
    q = {hosv: [0.0] * (1 + max(r for h, r, *_ in rules if h == hosv)) for hosv, *_ in rules}
    assert {initial for *_, initial, _ in rules} == {0.0}
    groups: dict[tuple[int, int], list[tuple]] = {}
    for row in fired:
        groups.setdefault((row[0], row[1]), []).append(row)
    for (iteration, hosv), part in sorted(groups.items()):
        outcome = outcomes[iteration]
        final = {"complete": learning.R, "deadlock": -learning.R}.get(outcome)
        states = [state_index(*row[3:7]) for row in part]
        expected = replay(q[hosv], [row[2] for row in part], states, table, final, learning.q_alpha,
                          learning.q_gamma, learning.q_step_reward)
        assert [tuple(row[7:]) for row in part] == list(zip(*expected))
    assert {(h, r): final for h, r, _, final in rules} == {(h, r): v for h, values in q.items()
                                                           for r, v in enumerate(values)}
    assert Outcome.COMPLETE.value in outcomes.values()


def test_the_run_command_runs_q_learning(tmp_path):
    from typer.testing import CliRunner

    from truss_des.cli.main import app

    db = tmp_path / "cli.db"
    result = CliRunner().invoke(app, ["run", "--set", "learning.learner=q-learning", "--hosv", "7", "--seed", "3",
                                      "--set", "convergence.max_iterations=5", "--db", str(db), "--quiet"],
                                env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    with sqlite3.connect(db) as c:
        assert c.execute("SELECT json_extract(config, '$.learning.learner'), iterations FROM runs").fetchone() == (
            "q-learning", 5)


# --- configuration ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(("learning", "message"), [
    ({"learner": "sarsa"}, "learning.learner"),
    ({"q_alpha": 0.0}, "learning.q_alpha"),
    ({"q_alpha": 1.5}, "learning.q_alpha"),
    ({"q_alpha": "0.1"}, "learning.q_alpha: .*must be a number"),
    ({"q_gamma": -0.1}, "learning.q_gamma"),
    ({"q_gamma": 1.01}, "learning.q_gamma"),
    ({"q_epsilon": 2.0}, "learning.q_epsilon"),
    ({"q_epsilon_decay": 0.0}, "learning.q_epsilon_decay"),
    ({"q_epsilon_decay": True}, "learning.q_epsilon_decay"),
    ({"q_epsilon_min": -0.5}, "learning.q_epsilon_min"),
    ({"q_epsilon": 0.05, "q_epsilon_min": 0.1}, r"learning.q_epsilon_min \(0.1\) must not exceed learning.q_epsilon"),
    ({"q_initial": 1e7}, "learning.q_initial"),
    ({"q_step_reward": -2e6}, "learning.q_step_reward"),
    ({"q_lambda": 0.5}, "learning.q_lambda: unknown key"),
])
def test_bad_values_of_the_q_learning_fields_are_refused_with_what_is_allowed(learning, message):
    with pytest.raises(ConfigError, match=message):
        build_config({"learning": learning})


def test_the_q_fields_are_fingerprint_neutral_at_their_defaults():
    """An existing configuration keeps its fingerprint; a q-learning run, or a changed q field, does not."""
    names = [name for section, name, _ in FINGERPRINT_NEUTRAL_DEFAULTS if name.startswith("q_")]
    assert len(names) == 7
    base = build_config({"hosv": 7})
    defaults = {name: build_config({}).learning.model_dump()[name] for name in names}
    assert build_config({"hosv": 7, "learning": defaults}).fingerprint() == base.fingerprint()
    assert build_config({"hosv": 7, "learning": Q}).fingerprint() != base.fingerprint()
    assert build_config({"hosv": 7, "learning": {"q_alpha": 0.2}}).fingerprint() != base.fingerprint()


def test_the_cli_refuses_a_bad_q_field_with_exit_2_and_writes_nothing(tmp_path):
    from typer.testing import CliRunner

    from truss_des.cli.main import app

    db = tmp_path / "never.db"
    result = CliRunner().invoke(app, ["run", "--set", "learning.learner=q-learning", "--set", "learning.q_gamma=2",
                                      "--db", str(db)], env={"COLUMNS": "200"})
    assert result.exit_code == 2
    assert "learning.q_gamma" in result.output and "Traceback" not in result.output
    assert not db.exists()


# --- the audit --------------------------------------------------------------------------------------------


def test_epsilon_greedy_probabilities_match_the_choice():
    from truss_des.sim.qlearning import epsilon_greedy_probabilities

    assert epsilon_greedy_probabilities([0.2, 0.7], 0.1) == [0.05, 0.05 + 0.9]
    assert epsilon_greedy_probabilities([0.3, 0.3], 0.5) == [0.5, 0.5]
    assert epsilon_greedy_probabilities([0.3, 0.3, 0.1], 0.0) == [0.5, 0.5, 0.0]
    assert epsilon_greedy_probabilities([-2.0], 0.5) == [1.0]
    assert epsilon_greedy_probabilities([], 0.5) == []


def test_the_audit_of_a_q_learning_deadlock_gives_epsilon_greedy_probabilities(tmp_path):
    """A stored Q-learning run audited: each real choice's probabilities are epsilon-greedy over the Q values,
    with the epsilon of the audited iteration before the update and of the next one after it."""
    from truss_des.audit import audit_iteration, list_deadlocks
    from truss_des.sim.qlearning import epsilon_greedy_probabilities

    db = tmp_path / "qa.db"
    data = {"hosv": 5, "seed": 3, "learning": {**Q, "q_epsilon": 0.5, "q_epsilon_decay": 0.5},
            "convergence": {"max_iterations": 8}}
    with open_store(db) as store:
        run_id = execute(build_config(data), store).run_id
    deadlocks = list_deadlocks(db, run_id)
    number = deadlocks.deadlocks[-1].iteration
    audit = audit_iteration(db, run_id, number)
    assert audit.run.learner == "q-learning"
    real = [c for c in audit.choices if c.is_choice]
    assert real
    for choice in real:
        before = [c.strength_before for c in choice.candidates]
        after = [c.strength_after for c in choice.candidates]
        assert [c.p_before for c in choice.candidates] == epsilon_greedy_probabilities(before, 0.5 * 0.5 ** (number - 1))
        assert [c.p_after for c in choice.candidates] == epsilon_greedy_probabilities(after, 0.5 * 0.5 ** number)


def test_the_agents_written_out_choice_is_the_pure_function_draw_for_draw(rule_set):
    """QAgent.choose (written out for speed) against epsilon_greedy on many random tables, states and epsilons:
    the same rule and the same number of draws."""
    import random

    from truss_des.sim.rules import complete_rule_set

    chooser = random.Random(5)
    rules = rule_set("three", [("# 0 1 #", 1), ("# 0 1 #", 2), ("# 0 1 #", 3), ("# 0 0 #", 0), ("# 0 0 #", 2),
                               ("# 1 # #", 0)])
    for rule_set_ in (rules, complete_rule_set()):
        config = build_config({"hosv": 1, "learning": Q})
        agent = make_agents(config, {0: rule_set_})[0]
        for _ in range(400):
            agent.strengths[:] = [chooser.choice([0.0, 0.25, -0.5, chooser.random()]) for _ in agent.strengths]
            agent.epsilon = chooser.choice([0.0, 0.3, 1.0])
            state = chooser.randrange(64)
            stream = [chooser.random() for _ in range(3)]
            agent._draws, agent._next = list(stream), 0
            got, used = agent.choose(state), agent._next
            source = iter(stream)
            calls = []
            expected = epsilon_greedy(agent.strengths, agent.table[state], agent.epsilon,
                                      lambda: calls.append(1) or next(source))
            assert (got, used) == (expected, len(calls))
