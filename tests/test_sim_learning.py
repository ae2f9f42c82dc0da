"""Reinforcement (paper section 2.2, Eqs. 1-6), strength updates, and how a run applies them.

Every expected value below is worked out by hand from the equations as printed in the paper, with
i = 1 the first fired rule; index 0 of a delta list is i = 1.
"""

from __future__ import annotations

import pytest

from truss_des.config import build_config
from truss_des.sim.learner import Convergence, LearningRun, reinforce
from truss_des.sim.learning import apply_updates, completion_deltas, deadlock_deltas, rewarded_prefix
from truss_des.sim.records import Outcome, expand_states, fired_rules


def close(actual: list[float], expected: list[float]) -> bool:
    return len(actual) == len(expected) and all(a == pytest.approx(e, abs=1e-12) for a, e in zip(actual, expected))


# --- Eq. 1: completion -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("n", "R", "expected"),
    [(1, 1.0, [1.0]), (3, 1.0, [1.0, 1.0, 1.0]), (2, 0.25, [0.25, 0.25]), (0, 1.0, [])],
)
def test_completion_rewards_every_fired_rule_with_R(n, R, expected):
    """Eq. 1 gives each of the n fired rules the same reward +R."""
    assert close(completion_deltas(n, R), expected)


# --- Eqs. 2-6: deadlock ----------------------------------------------------------------------------

HAND_COMPUTED = [
    # method, n, R, G, half, deltas for i = 1..n
    # (a) Eq. 2: ST(i) -= R
    ("a", 1, 1.0, 0.5, "floor", [-1.0]),
    ("a", 3, 1.0, 0.5, "floor", [-1.0, -1.0, -1.0]),
    ("a", 2, 2.0, 0.25, "floor", [-2.0, -2.0]),
    # (b) Eq. 3: ST(i) -= R G^(i-1): 1, G, G^2 ...
    ("b", 1, 1.0, 0.5, "floor", [-1.0]),
    ("b", 3, 1.0, 0.5, "floor", [-1.0, -0.5, -0.25]),
    ("b", 3, 2.0, 0.25, "floor", [-2.0, -0.5, -0.125]),
    # (c) Eq. 4: ST(i) -= R G^(n-i): the last fired rule gets the full penalty
    ("c", 1, 1.0, 0.5, "floor", [-1.0]),
    ("c", 3, 1.0, 0.5, "floor", [-0.25, -0.5, -1.0]),
    ("c", 4, 2.0, 0.25, "floor", [-2 / 64, -2 / 16, -0.5, -2.0]),
    # (d) Eq. 5: ST(i) += R (1 - 2 G^(n-i)); n=3, G=.5: 1-2/4=.5, 1-2/2=0, 1-2=-1
    ("d", 1, 1.0, 0.5, "floor", [-1.0]),
    ("d", 3, 1.0, 0.5, "floor", [0.5, 0.0, -1.0]),
    # n=4, R=2, G=1/4: 2(1-2/64)=1.9375, 2(1-2/16)=1.75, 2(1-2/4)=1, 2(1-2)=-2
    ("d", 4, 2.0, 0.25, "floor", [1.9375, 1.75, 1.0, -2.0]),
    # (e) Eq. 6: i <= n/2: += R G^(i-1); i > n/2: -= R G^(n-i)
    ("e", 2, 1.0, 0.5, "floor", [1.0, -1.0]),
    ("e", 4, 1.0, 0.5, "floor", [1.0, 0.5, -0.5, -1.0]),
    # odd n: floor(5/2)=2 rules rewarded, ceil(5/2)=3 rewarded
    ("e", 5, 1.0, 0.5, "floor", [1.0, 0.5, -0.25, -0.5, -1.0]),
    ("e", 5, 1.0, 0.5, "ceil", [1.0, 0.5, 0.25, -0.5, -1.0]),
    ("e", 3, 1.0, 0.5, "floor", [1.0, -0.5, -1.0]),
    ("e", 3, 1.0, 0.5, "ceil", [1.0, 0.5, -1.0]),
    # n = 1: floor(1/2)=0 -> the only rule is penalised; ceil(1/2)=1 -> it is rewarded
    ("e", 1, 1.0, 0.5, "floor", [-1.0]),
    ("e", 1, 1.0, 0.5, "ceil", [1.0]),
    ("e", 4, 2.0, 0.25, "ceil", [2.0, 0.5, -0.5, -2.0]),
]


@pytest.mark.parametrize(("method", "n", "R", "G", "half", "expected"), HAND_COMPUTED)
def test_deadlock_deltas_match_hand_computed_values(method, n, R, G, half, expected):
    """Each deadlock method returns, for i = 1..n, exactly the delta its equation gives."""
    assert close(deadlock_deltas(method, n, R, G, half), expected)


@pytest.mark.parametrize("method", ["a", "b", "c", "d", "e"])
def test_deadlock_deltas_of_an_empty_sequence_are_empty(method):
    """An HOSV that fired nothing gets no updates under any method."""
    assert deadlock_deltas(method, 0, 1.0, 0.5) == []


@pytest.mark.parametrize(("n", "half", "prefix"), [(1, "floor", 0), (1, "ceil", 1), (4, "floor", 2),
                                                   (4, "ceil", 2), (7, "floor", 3), (7, "ceil", 4)])
def test_rewarded_prefix_rounds_odd_n_as_configured(n, half, prefix):
    """Method (e) rewards floor(n/2) or ceil(n/2) leading rules, identical for even n."""
    assert rewarded_prefix(n, half) == prefix


def test_unknown_deadlock_method_is_rejected():
    """A method outside a-e raises instead of silently reinforcing nothing."""
    with pytest.raises(ValueError, match="'f'"):
        deadlock_deltas("f", 3, 1.0, 0.5)


# --- applying deltas to strengths ------------------------------------------------------------------


def test_apply_updates_clips_at_one_and_at_zero():
    """Strengths that would leave [0, 1] are clipped to its bounds, and before/after are reported."""
    strengths = [0.5, 0.9, 0.2]
    pairs = apply_updates(strengths, [1, 2], [0.5, -0.5], clip=True)
    assert pairs == [(0.9, 1.0), (0.2, 0.0)]
    assert strengths == [0.5, 1.0, 0.0]


def test_apply_updates_without_clipping_leaves_the_unit_interval():
    """With clipping off, strengths have no ceiling but never fall below the floor (0 by default), so the
    roulette's weights stay non-negative (issue 12, reading 4)."""
    strengths = [0.9, 0.2]
    apply_updates(strengths, [0, 1], [0.5, -0.5], clip=False)
    assert strengths == [pytest.approx(1.4), 0.0]


def test_rule_fired_twice_is_updated_sequentially_with_clipping_in_between():
    """A rule fired at i=1 and i=3 sees its clipped i=1 result at i=3 (not the clipped sum)."""
    strengths = [0.5, 0.5]
    deltas = deadlock_deltas("e", 3, 1.0, 0.5, "ceil")  # [+1, +0.5, -1]
    pairs = apply_updates(strengths, [0, 1, 0], deltas, clip=True)
    # rule 0: 0.5 + 1 = 1.5 -> 1.0; then 1.0 - 1 = 0.0 (adding +1-1 at once would leave 0.5)
    assert pairs == [(0.5, 1.0), (0.5, 1.0), (1.0, 0.0)]
    assert strengths == [0.0, 1.0]


def test_firing_without_a_rule_changes_no_strength():
    """A firing with rule id None (nothing matched) leaves every strength as it was."""
    strengths = [0.5, 0.5]
    pairs = apply_updates(strengths, [None, 1], [-1.0, -0.5], clip=True)
    assert strengths == [0.5, 0.0]
    assert pairs[1] == (0.5, 0.0)


def test_apply_updates_rejects_mismatched_lengths():
    """One delta per fired rule is required; a length mismatch is an error, not a silent truncation."""
    with pytest.raises(ValueError):
        apply_updates([0.5], [0, 0], [1.0], clip=True)


# --- reinforcement inside a run ---------------------------------------------------------------------


def test_deadlock_reinforces_each_hosvs_own_sequence_with_method_c(run_once, team):
    """After a scripted (a) deadlock, every HOSV's trace carries Eq. 4's deltas and chained strengths."""
    config = build_config({"hosv": 2, "truss": {"triangles": 1}, "iteration": {"deadlock_period": 5},
                           "learning": {"method": "c"}})
    episode = run_once(config.to_dict(), team("builder", "builder"))
    assert episode.outcome is Outcome.DEADLOCK
    fired = fired_rules(expand_states(reinforce(config, episode)))
    for hosv in (0, 1):
        mine = [f for f in fired if f.hosv == hosv]
        # each fired 7 rules (steps 0..6): bring, continue, then 5 stays holding the beam
        assert [f.order for f in mine] == [1, 2, 3, 4, 5, 6, 7]
        assert [f.delta for f in mine] == [-1 / 64, -1 / 32, -1 / 16, -1 / 8, -1 / 4, -1 / 2, -1.0]
        # bring (rule 0): 0.5 - 1/64; continue (rule 1): 0.5 - 1/32; the stay rule (2) fired five times:
        # 0.5 - 1/16 = .4375, - 1/8 = .3125, - 1/4 = .0625, - 1/2 -> clipped 0, - 1 -> 0
        assert [f.rule_id for f in mine] == [0, 1, 2, 2, 2, 2, 2]
        assert [f.strength_after for f in mine] == [0.484375, 0.46875, 0.4375, 0.3125, 0.0625, 0.0, 0.0]
        assert [f.strength_before for f in mine] == [0.5, 0.5, 0.5, 0.4375, 0.3125, 0.0625, 0.0]
    agent_strengths = [h.agent.strengths for h in episode.hosvs]
    assert agent_strengths[0][:3] == [0.484375, 0.46875, 0.0]


def test_completion_reinforces_every_fired_rule_with_plus_R(run_once, team):
    """A scripted completed iteration adds R to every fired rule (clipped at 1)."""
    config = build_config({"hosv": 3, "truss": {"triangles": 1}, "learning": {"R": 0.25}})
    episode = run_once(config.to_dict(), team("builder", "builder", "connector"))
    assert episode.outcome is Outcome.COMPLETE
    fired = fired_rules(expand_states(reinforce(config, episode)))
    assert fired and all(f.delta == 0.25 for f in fired)
    assert all(f.strength_after == min(1.0, f.strength_before + 0.25) for f in fired)


def test_deadlock_scope_waiting_reinforces_only_the_waiting_hosvs(run_once, team):
    """With deadlock_scope='waiting', HOSVs that wait for nothing at detection get zero deltas."""
    data = {"hosv": 4, "truss": {"triangles": 1}, "iteration": {"deadlock_period": 5},
            "learning": {"method": "a", "deadlock_scope": "waiting"}}
    config = build_config(data)
    episode = run_once(data, team("idle_connector", "idle_builder", "idle_builder", "connector"))
    waiting = {w.hosv for w in episode.deadlock.waits if w.waiting_for is not None}
    assert waiting == {3}
    fired = fired_rules(expand_states(reinforce(config, episode)))
    assert all(f.delta == 0.0 for f in fired if f.hosv != 3)
    assert [f.delta for f in fired if f.hosv == 3] == [-1.0] * sum(1 for f in fired if f.hosv == 3)


@pytest.mark.parametrize(("policy", "deltas"), [("none", [0.0] * 4), ("deadlock", [-1.0] * 4)])
def test_step_cap_reinforcement_follows_its_setting(run_once, team, policy, deltas):
    """An iteration that hits the step cap reinforces nothing ('none') or as a deadlock ('deadlock')."""
    data = {"hosv": 1, "truss": {"triangles": 1}, "iteration": {"max_steps": 4},
            "learning": {"method": "a", "step_cap_reinforcement": policy}}
    episode = run_once(data, team("homebody"))
    assert episode.outcome is Outcome.STEP_CAP and episode.steps == 4
    assert [f.delta for f in fired_rules(expand_states(reinforce(build_config(data), episode)))] == deltas


# --- convergence ------------------------------------------------------------------------------------


def test_convergence_needs_a_full_window_of_equal_completed_steps():
    """With tolerance 0, the window must hold `window` completed iterations with identical steps."""
    watch = Convergence(window=3, tolerance=0.0)
    results = [watch.add(Outcome.COMPLETE, s) for s in (12, 10, 10)]
    assert results == [False, False, False]
    assert watch.add(Outcome.COMPLETE, 10) is True
    assert watch.steps == 10


def test_convergence_window_restarts_after_a_deadlock():
    """A deadlock or step cap empties the window, so convergence needs `window` fresh completions."""
    watch = Convergence(window=2, tolerance=0.0)
    assert watch.add(Outcome.COMPLETE, 10) is False
    assert watch.add(Outcome.DEADLOCK, 7) is False
    assert watch.add(Outcome.COMPLETE, 10) is False
    assert watch.add(Outcome.STEP_CAP, 500) is False
    assert watch.add(Outcome.COMPLETE, 10) is False
    assert watch.add(Outcome.COMPLETE, 10) is True


def test_convergence_tolerance_is_a_relative_spread():
    """Steps 10 and 11 converge at tolerance 0.1 (spread 1 <= 0.1*10) but not at 0.05."""
    loose, tight = Convergence(2, 0.1), Convergence(2, 0.05)
    assert [loose.add(Outcome.COMPLETE, s) for s in (10, 11)] == [False, True]
    assert [tight.add(Outcome.COMPLETE, s) for s in (10, 11)] == [False, False]


def test_scripted_team_converges_after_one_window(team, form):
    """A deterministic cooperative team completes identically every iteration and converges at `window`."""
    config = build_config({"hosv": 3, "truss": {"triangles": 1},
                           "convergence": {"window": 4, "max_iterations": 10}})
    run = LearningRun(config, rule_sets=team("builder", "builder", "connector"), form=form)
    records = list(run)
    summary = run.summary()
    assert [r.outcome for r in records] == [Outcome.COMPLETE] * 4
    assert summary.converged and summary.convergence_iteration == 4
    assert summary.learned_steps == records[0].steps == summary.best_steps


def test_sequence_choices_reinforces_only_firings_with_a_choice(run_once, rule_set):
    """With learning.sequence='choices', i = 1..n runs over firings where several rules matched; others get 0."""
    # at the JEM two rules match (bring at strength 1, connect at strength 0: always bring); elsewhere one
    chooser = rule_set("chooser", [("# 0 1 #", 1), ("# 0 1 #", 2), ("1 3 # #", 1), ("# 1 # 0", 0)],
                       [1.0, 0.0, 0.5, 0.5])
    data = {"hosv": 2, "truss": {"triangles": 1}, "iteration": {"deadlock_period": 5},
            "learning": {"method": "c", "sequence": "choices"}}
    episode = run_once(data, {0: chooser, 1: chooser})
    assert episode.deadlock.kind.value == "a"
    fired = fired_rules(expand_states(reinforce(build_config(data), episode)))
    for hosv in (0, 1):
        # the one choice (step 0) is the whole sequence: n = 1, Eq. 4 gives -R G^0 = -1
        assert [f.delta for f in fired if f.hosv == hosv] == [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
